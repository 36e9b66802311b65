#!/bin/bash
# The runs behind docs/failures.md's before/after counts (#21): the five single objects with
# two scorers, a short YCB pile and a procedural pile, all seeded. Usage: scripts/failure_runs.sh OUT
#   then: cell report OUT/single5 OUT/ycbpile OUT/procpile --failures --per-object
set -euo pipefail
O=${1:?usage: scripts/failure_runs.sh OUT}; C=${CELL:-cell}; Y=${YCB:-../shared/ycb}
nice -n 5 $C run --protocol single --rounds 10 --seed 300 --objects-dir "$Y" \
  --object-names sugar_box,cracker_box,potted_meat_can,bleach_cleanser,plate --scorer pointnetgpd-3,antipodal --no-rerun --out "$O/single5"
nice -n 5 $C run --protocol pile --objects 5 --rounds 3 --seed 100 --objects-dir "$Y" --object-set ycb-train --scorer pointnetgpd-3 --no-rerun --out "$O/ycbpile"
nice -n 5 $C run --protocol pile --objects 5 --rounds 4 --seed 100 --scorer pointnetgpd-3 --no-rerun --out "$O/procpile"

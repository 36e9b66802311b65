"""`cell run --viewer` / `--viewer-url URL`: watch a run while it goes. The recording streams to a
Rerun viewer as well as to run.rrd (the file is written either way).

``--viewer`` spawns a native viewer on this machine (it needs a display); ``--viewer-url`` streams
to a viewer or server that is already listening, e.g. ``rerun --serve-web`` on a headless machine,
then opened in a browser from anywhere (docs/viewing.md).
"""

from __future__ import annotations

import os
from pathlib import Path

from cell.errors import UserError

DEFAULT_PORT = 9876


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def headless_message(recording: Path) -> str:
    return (
        "--viewer: no display here ($DISPLAY and $WAYLAND_DISPLAY are unset), so no viewer was started; "
        f"the run is recorded to {recording} as always. To watch it live, start `rerun --serve-web` on this "
        f"machine and pass `--viewer-url rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy`, then open "
        "http://THIS-MACHINE:9090 in a browser; or open the file afterwards with `cell replay`."
    )


def viewer_address(
    spawn: bool, url: str | None, recording: Path, workers: int = 1, recorded: bool = True
) -> tuple[str | None, str | None]:
    """(the gRPC address the run's recording streams to, or None; a note for the console, or None)."""
    if not spawn and url is None:
        return None, None
    if not recorded:
        raise UserError("--viewer/--viewer-url show the run's recording: drop --no-rerun")
    if spawn and url is not None:
        raise UserError("--viewer spawns a viewer here and --viewer-url streams to a running one: choose one")
    if workers > 1:
        raise UserError(
            "--viewer/--viewer-url stream one process's recording; with --workers each round runs in its own "
            "process. Run without --workers to watch live, or open run.rrd when the run ends (cell replay)"
        )
    if url is not None:
        if not url.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise UserError(f"--viewer-url {url!r}: expected rerun+http://HOST:PORT/proxy")
        return url, f"streaming the recording to {url} (and to {recording})"
    if not has_display():
        return None, headless_message(recording)
    import rerun as rr

    rr.spawn(port=DEFAULT_PORT, connect=False)  # a viewer already on the port is reused
    address = f"rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy"
    return address, f"viewer started; streaming the recording to it (and to {recording})"

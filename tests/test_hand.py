"""The hand model: defaults agree with the URDF's collision geometry; frame helpers are rigid."""

from __future__ import annotations

import numpy as np
import pytest

from cell.grasping.hand import ROBOTIQ_2F85, measure_robotiq_2f85


@pytest.fixture(scope="module")
def measured() -> dict[str, float]:
    return measure_robotiq_2f85()


def test_defaults_match_urdf_measurement(measured: dict[str, float]) -> None:
    for name, value in measured.items():
        assert getattr(ROBOTIQ_2F85, name) == pytest.approx(value, abs=5e-4), name


def test_measured_stroke_is_the_2f85s(measured: dict[str, float]) -> None:
    # Robotiq's data sheet: 85 mm stroke; the URDF's pads open to about 86 mm
    assert 0.084 < measured["max_width"] < 0.088
    assert measured["min_width"] < 0.003
    assert measured["finger_length"] == pytest.approx(0.0375, abs=1e-4)


def test_frame_helpers_are_rigid_transforms() -> None:
    for T in (ROBOTIQ_2F85.T_grasp_base(), ROBOTIQ_2F85.T_grasp_tcp()):
        R = T[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3))
        assert np.linalg.det(R) == pytest.approx(1.0)
    Tb = ROBOTIQ_2F85.T_grasp_base()
    # base z (approach) is grasp x; base origin lies behind the hand bottom
    assert np.allclose(Tb[:3, 2], [1.0, 0.0, 0.0])
    assert Tb[0, 3] == pytest.approx(-ROBOTIQ_2F85.base_to_bottom)
    assert ROBOTIQ_2F85.outer_width == pytest.approx(0.086 + 2 * 0.0255, abs=1e-3)


def test_tcp_agrees_with_the_composed_robot_description() -> None:
    from robots import description
    # the SIM helper's tcp link sits at the pads' centre; here: hand bottom + tcp_offset from the mount
    assert ROBOTIQ_2F85.base_to_bottom + ROBOTIQ_2F85.tcp_offset == pytest.approx(
        description.TCP_OFFSET_FROM_TOOL0, abs=5e-4
    )


def test_pads_descent_is_the_urdfs() -> None:
    from cell.grasping.hand import _PAD_PATH, measure_pad_path

    assert np.abs(measure_pad_path() - _PAD_PATH).max() < 0.002
    half = 0.5 * (ROBOTIQ_2F85.max_width - ROBOTIQ_2F85.min_width)
    assert ROBOTIQ_2F85.pad_descent(np.array([0.0, half])) == pytest.approx([0.0, ROBOTIQ_2F85.closing_rise])

"""Robotiq 2F-85 driver against a loopback server speaking the URCap socket protocol."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fakes.robotiq_server import PHYSICAL_CLOSED, FakeRobotiqServer

from robots.errors import DeviceTimeoutError, NotConnectedError
from robots.robotiq import ObjectStatus, RobotiqCalibration, RobotiqGripper
from robots.robotiq.protocol import ProtocolError, parse_get_reply, set_command
from robots.settings.hardware import RobotiqConfig


def _cfg(server: FakeRobotiqServer, **kw: object) -> RobotiqConfig:
    # 2 s per reply: a full suite's garbage collections pause 0.35-1.5 s under load (the timeout tests set their own)
    base = dict(host=server.host, port=server.port, reply_timeout_s=2.0, move_timeout_s=2.0, activation_timeout_s=2.0)
    base.update(kw)
    return RobotiqConfig(**base)  # type: ignore[arg-type]


@pytest.fixture
def server() -> Iterator[FakeRobotiqServer]:
    with FakeRobotiqServer(activation_time=0.05) as srv:
        yield srv


def test_protocol_lines() -> None:
    assert set_command({"POS": 10, "SPE": 255, "GTO": 1}) == b"SET POS 10 SPE 255 GTO 1\n"
    assert parse_get_reply("POS", "POS 17") == 17
    with pytest.raises(ProtocolError, match="OBJ"):
        parse_get_reply("OBJ", "ack")
    with pytest.raises(ValueError, match="0-255"):
        set_command({"POS": 300})
    with pytest.raises(ValueError, match="not writable"):
        set_command({"STA": 1})


def test_calibration_round_trip() -> None:
    cal = RobotiqCalibration(open_count=3, closed_count=227, open_width=0.085, closed_width=0.0)
    assert cal.count(0.085) == 3 and cal.count(0.0) == 227
    for w in (0.0, 0.01, 0.04, 0.085):
        assert abs(cal.width(cal.count(w)) - w) < 0.0004  # one count is 0.38 mm
    with pytest.raises(ValueError, match="stroke"):
        cal.count(0.1)
    with pytest.raises(ValueError, match="exceeds"):
        cal.speed_count(0.5)


def test_activates_on_connect(server: FakeRobotiqServer) -> None:
    g = RobotiqGripper(_cfg(server))
    try:
        cmds = server.commands()
        # reset first, then activation, then polls STA until active
        assert cmds.index("SET ACT 0 ATR 0") < cmds.index("SET ACT 1 ATR 0")
        assert server.state.sta == 3 and g.is_active()
    finally:
        g.disconnect()


def test_open_close_without_object(server: FakeRobotiqServer) -> None:
    g = RobotiqGripper(_cfg(server, closed_count=PHYSICAL_CLOSED))
    try:
        res = g.close(speed=0.15, force=100.0)
        assert not res.object_detected
        assert res.width == pytest.approx(0.0, abs=1e-4)
        assert g.last_object_status == ObjectStatus.AT_POSITION
        # FOR 100 N -> (100-20)/(235-20)*255 = 95
        assert any(c.startswith("SET POS 255 SPE 255 FOR 95 GTO 1") for c in server.commands())
        res = g.open(width=0.05)
        assert not res.object_detected
        assert res.width == pytest.approx(0.05, abs=0.0005)
        assert g.width() == pytest.approx(0.05, abs=0.0005)
    finally:
        g.disconnect()


def test_object_detected_while_closing() -> None:
    obj_count = 120  # an object about 40 mm wide
    with FakeRobotiqServer(object_at=obj_count, activation_time=0.05) as srv:
        g = RobotiqGripper(_cfg(srv, closed_count=PHYSICAL_CLOSED))
        try:
            res = g.close(speed=0.15)
            assert res.object_detected
            assert g.object_status() == ObjectStatus.STOPPED_INNER
            assert res.width == pytest.approx(g.calibration.width(obj_count), abs=1e-9)
            assert 0.035 < res.width < 0.045
        finally:
            g.disconnect()


def test_slow_reply_is_a_timeout_then_recovers(server: FakeRobotiqServer) -> None:
    g = RobotiqGripper(_cfg(server, reply_timeout_s=0.3))
    try:
        server.slow["GET POS"] = 1.0
        with pytest.raises(DeviceTimeoutError, match=r"did not reply to 'GET POS' within 0.3 s"):
            g.width()
        assert not g.socket.connected  # a late reply must not be read as the next answer
        server.slow.clear()
        before = server.connections
        assert g.width() == pytest.approx(0.085, abs=1e-9)
        assert server.connections == before + 1  # reconnected
    finally:
        g.disconnect()


def test_dropped_connection_is_a_clear_error(server: FakeRobotiqServer) -> None:
    g = RobotiqGripper(_cfg(server))
    try:
        server.drop_on = "SET POS"
        with pytest.raises(NotConnectedError, match=r"dropped.*SET POS 255"):
            g.close()
        # the next command reconnects
        assert g.width() == pytest.approx(0.085, abs=1e-9)
    finally:
        g.disconnect()


def test_connection_refused_names_the_address() -> None:
    with FakeRobotiqServer() as srv:
        host, port = srv.host, srv.port
    with pytest.raises(NotConnectedError, match=f"{host}:{port}"):
        RobotiqGripper(RobotiqConfig(host=host, port=port, reply_timeout_s=0.3))


def test_move_before_activation_times_out(server: FakeRobotiqServer) -> None:
    g = RobotiqGripper(_cfg(server, move_timeout_s=0.2), connect=False)
    try:
        g.connect(activate=False)
        with pytest.raises(DeviceTimeoutError, match="POS 255.*FLT=7"):
            g.close()
        assert server.state.flt == 7
    finally:
        g.disconnect()


def test_calibrate_measures_end_counts(server: FakeRobotiqServer) -> None:
    g = RobotiqGripper(_cfg(server, closed_count=200))
    try:
        cal = g.calibrate()
        assert (cal.open_count, cal.closed_count) == (0, PHYSICAL_CLOSED)
    finally:
        g.disconnect()


def test_a_register_value_outside_a_byte_is_refused() -> None:
    """A position of -40 or 300 counts cannot come from the gripper: clamped, it read as fully
    open (VERIFY 'holding at 85 mm' on every attempt) or closed."""
    for line in ("POS -40", "POS 300", "OBJ 256"):
        with pytest.raises(ProtocolError, match="outside 0-255"):
            parse_get_reply(line.split()[0], line)
    assert parse_get_reply("POS", "POS 255") == 255 and parse_get_reply("POS", "POS 0") == 0


class _TrickleServer:
    """Accepts one connection and answers every request one byte at a time, a byte per ``gap``
    seconds, never ending the line (a wedged URCap, a flaky link)."""

    def __init__(self, gap: float) -> None:
        import socket
        import threading

        self.gap, self.stop = gap, threading.Event()
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.host, self.port = self.sock.getsockname()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        conn, _ = self.sock.accept()
        with conn:
            conn.recv(64)
            while not self.stop.wait(self.gap):
                try:
                    conn.sendall(b"P")
                except OSError:
                    return

    def close(self) -> None:
        self.stop.set()
        self.sock.close()


def test_a_reply_that_never_ends_times_out_in_all() -> None:
    """The reply timeout bounds the whole reply, not each byte: bytes every 50 ms under a 0.3 s
    timeout (before: each recv waited 0.3 s afresh, so the call waited as long as bytes came)."""
    from robots.robotiq.client import RobotiqSocket

    srv = _TrickleServer(gap=0.05)
    sock = RobotiqSocket(srv.host, srv.port, timeout=0.3)
    try:
        with pytest.raises(DeviceTimeoutError, match=r"did not reply to 'GET POS' within 0.3 s"):
            sock.get("POS")
        assert not sock.connected
    finally:
        srv.close()
        sock.close()


def test_an_object_status_outside_0_to_3_is_a_sensor_error(server: FakeRobotiqServer) -> None:
    """A byte, so the protocol takes it, but no OBJ status: before, a plain ValueError (outside the
    HardwareError types: a traceback from the move home before a round)."""
    from robots.errors import SensorError

    g = RobotiqGripper(_cfg(server))
    try:
        real_get = g.socket.get
        g.socket.get = lambda name: 7 if name == "OBJ" else real_get(name)  # type: ignore[method-assign]
        with pytest.raises(SensorError, match="OBJ 7 is not a status"):
            g.object_status()
        with pytest.raises(SensorError, match="OBJ 7 is not a status"):
            g.close()
    finally:
        g.disconnect()

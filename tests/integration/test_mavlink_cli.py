"""``formflight mavlink export|stream``: success paths and every bad-input path exits 2 with one line."""

from __future__ import annotations

import json
import os
import socket
import threading
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim.cli import cli  # noqa: E402
from sim.mavlink import read_tlog  # noqa: E402
from sim.results import SCENARIO_JSON, SimResult  # noqa: E402


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small hand-made run directory: 3 UAVs, 1.5 s at 40 Hz, with an [origin]."""
    d = tmp_path_factory.mktemp("run")
    T, n = 61, 3
    t = np.arange(T) * 0.025
    x = np.zeros((T, n, 6))
    x[..., 0] = 40 * t[:, None] - 30 * np.arange(n)
    x[..., 1] = 100.0
    x[..., 3] = 40.0
    u = np.zeros((T, n, 3))
    u[..., 1] = 9.8
    u[..., 2] = 30.0 * np.sin(4 * t)[:, None]  # beyond 45 deg of bank at times: clamps to report
    v = np.zeros((T, n, 3))
    v[..., 0] = 40.0
    z = np.zeros((T, n - 1, 3))
    SimResult(t, x, u, u, x[..., :3].copy(), v, z, z, z, np.zeros(T, int), ("F1",)).save_npz(d)
    (d / SCENARIO_JSON).write_text(json.dumps({"origin": {"lat_deg": 47.4, "lon_deg": 8.5, "alt_m": 410.0}}))
    return d


def _invoke(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(cli, ["mavlink", *args])
    return res.exit_code, res.output


def test_export_profiles_and_clamp_report(run_dir: Path, tmp_path: Path) -> None:
    for prof, typ in (
        ("ardupilot", "SET_ATTITUDE_TARGET"),
        ("px4", "SET_POSITION_TARGET_GLOBAL_INT"),
        ("raw", "SET_POSITION_TARGET_LOCAL_NED"),
    ):
        out = tmp_path / f"{prof}.tlog"
        code, text = _invoke(
            "export",
            str(run_dir),
            "--profile",
            prof,
            "--out",
            str(out),
            "--rate-hz",
            "20",
            "--start-time",
            "2026-05-01T12:00:00Z",
            "--sysid-base",
            "40",
        )
        assert code == 0, text
        assert "clamped setpoints:" in text
        msgs = read_tlog(out, (typ,))
        assert len(msgs) == 3 * 31 and {m.get_srcSystem() for _, m in msgs} == {40, 41, 42}
        assert msgs[0][0] == 1_777_636_800_000_000  # 2026-05-01T12:00:00Z in us
    code, text = _invoke("export", str(run_dir), "--out", str(tmp_path / "a.tlog"))
    assert code == 0 and "clamped setpoints: " in text and "bank" in text


BAD_ARGS = [
    ["export", "/nonexistent/run", "--out", "x.tlog"],
    ["export", "RUN", "--out", "OUT", "--profile", "inav"],
    ["export", "RUN", "--out", "OUT", "--start-time", "yesterday"],
    ["export", "RUN", "--out", "OUT", "--signing-key", "/nonexistent/key"],
    ["export", "RUN", "--out", "OUT", "--signing-key", "SHORTKEY"],
    ["export", "RUN", "--out", "OUT", "--signing-key", "SHORTKEY", "--passphrase", "x"],
    ["export", "RUN", "--out", "OUT", "--bank-max-deg", "120"],
    ["export", "RUN", "--out", "OUT", "--profile", "px4", "--rate-hz", "1"],
    ["export", "RUN", "--out", "OUT", "--origin", "north-pole"],
    ["export", "RUN", "--out", "OUT", "--sysid-base", "254"],
    ["stream", "RUN", "--to", "udpin:0.0.0.0:14550"],
    ["stream", "RUN", "--to", "udpout:192.168.0.10:14550"],
    ["stream", "RUN", "--to", "/dev/ttyUSB0,57600"],
    ["stream", "RUN", "--to", "smoke-signals"],
    ["stream", "RUN", "--to", "udpout:127.0.0.1:14550", "--to", "udpout:127.0.0.1:14551"],
    ["stream", "RUN", "--to", "tcp:127.0.0.1:PORT"],
    ["stream", "RUN", "--to", "/dev/ttyFORMFLIGHT9", "--allow-remote"],
    ["stream", "RUN", "--to", "udpout:127.0.0.1:9", "--speed", "0"],
    ["stream", "/nonexistent/scenario.toml", "--to", "udpout:127.0.0.1:9"],
    ["stream", "RUN", "--to", "udpout:127.0.0.1:PORT", "--wait-heartbeat", "--timeout", "0.3"],
]


@pytest.mark.parametrize("args", BAD_ARGS)
def test_bad_input_exits_2(run_dir: Path, tmp_path: Path, args: list[str]) -> None:
    (tmp_path / "short.key").write_bytes(b"0123")
    closed = socket.socket()
    closed.bind(("127.0.0.1", 0))
    port = str(closed.getsockname()[1])
    closed.close()  # nothing listens there now
    sub = {"RUN": str(run_dir), "OUT": str(tmp_path / "o.tlog"), "SHORTKEY": str(tmp_path / "short.key")}
    argv = [sub.get(a, a).replace("PORT", port) for a in args]
    code, text = _invoke(*argv)
    assert code == 2, text
    assert "Traceback" not in text
    assert not (tmp_path / "o.tlog").exists()
    if "--wait-heartbeat" in args:
        assert "sysid 1" in text and f"127.0.0.1:{port}" in text


def test_stream_run_dir_to_loopback_signed(run_dir: Path, tmp_path: Path) -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.5)
    got: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                got.append(rx.recv(65536))
            except (TimeoutError, OSError):
                return

    th = threading.Thread(target=drain, daemon=True)
    th.start()
    port = rx.getsockname()[1]
    code, text = _invoke(
        "stream",
        str(run_dir),
        "--to",
        f"udpout:127.0.0.1:{port}",
        "--profile",
        "raw",
        "--speed",
        "10",
        "--passphrase",
        "formation",
    )
    th.join(3.0)
    rx.close()
    assert code == 0, text
    assert "stream finished:" in text and text.count("clamped setpoints") == 1  # printed once
    parser = mavlink.MAVLink(None)
    import hashlib

    parser.signing.secret_key = hashlib.sha256(b"formation").digest()
    msgs = [m for d in got for m in (parser.parse_buffer(d) or [])]
    assert sum(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for m in msgs) == 3 * 38  # 25 Hz over 1.5 s
    assert parser.signing.goodsig_count == len(msgs)


def test_stream_scenario_runs_it_first(tmp_path: Path) -> None:
    from scenarios import SCENARIO_DIR

    text = (
        (Path(SCENARIO_DIR) / "paper_scenario1.toml")
        .read_text()
        .replace("duration_s = 30.0", "duration_s = 1.0")
    )
    scn = tmp_path / "short.toml"
    scn.write_text(text)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    port = rx.getsockname()[1]
    code, out = _invoke(
        "stream", str(scn), "--to", f"udpout:127.0.0.1:{port}", "--profile", "px4", "--speed", "20"
    )
    rx.close()
    assert code == 0, out
    assert "stream finished:" in out and "SET_POSITION_TARGET_GLOBAL_INT 77" in out  # 7 UAVs x 11 at 10 Hz


@pytest.mark.parametrize("args", BAD_ARGS)
def test_every_error_line_has_the_one_prefix(
    run_dir: Path, tmp_path: Path, args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    from sim.cli import main
    from sim.cli.common import ERROR_PREFIX

    (tmp_path / "short.key").write_bytes(b"0123")
    sub = {"RUN": str(run_dir), "OUT": str(tmp_path / "o.tlog"), "SHORTKEY": str(tmp_path / "short.key")}
    argv = [sub.get(a, a).replace("PORT", "9") for a in args]
    code = main(["mavlink", *argv])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and lines, err
    assert lines[-1].startswith(ERROR_PREFIX), err
    assert not any(ln.lower().startswith("error:") for ln in lines), err


def test_run_with_two_endpoints_names_no_wrong_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sim.cli import main

    out = tmp_path / "r"
    code = main(
        ["run", "--out", str(out), "--no-figures", "--mavlink", "udpout:127.0.0.1:9", "--mavlink", "udpout:127.0.0.1:8"]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("formflight: error: 2 endpoints for 7 UAVs"), err
    assert "--to" not in err and not out.exists()


def _params(cmd: object) -> dict[str, object]:
    return {p.name: p for p in cmd.params}  # type: ignore[attr-defined]


def test_one_default_profile_and_help_for_every_mavlink_option() -> None:
    from sim.cli.mavlink import mavlink_cmd
    from sim.cli.run import run
    from sim.mavlink import MavlinkConfig
    from sim.mavlink.stream import live_sink_for_run

    export, stream = mavlink_cmd.commands["export"], mavlink_cmd.commands["stream"]
    run_p = _params(run)
    defaults = {
        "run --mavlink-profile": run_p["mavlink_profile"].default,  # type: ignore[attr-defined]
        "export --profile": _params(export)["profile"].default,  # type: ignore[attr-defined]
        "stream --profile": _params(stream)["profile"].default,  # type: ignore[attr-defined]
        "MavlinkConfig": MavlinkConfig().profile,
        "live_sink_for_run": live_sink_for_run.__kwdefaults__["profile"],  # type: ignore[index]
    }
    assert len(set(defaults.values())) == 1, defaults
    opts = [*export.params, *stream.params, run_p["mavlink_to"], run_p["mavlink_profile"], run_p["allow_remote"]]
    missing = [p.name for p in opts if isinstance(p, click.Option) and not (p.help or "").strip()]
    assert missing == []


def test_export_never_replaces_an_existing_file_without_force(run_dir: Path, tmp_path: Path) -> None:
    """formflight cannot tell its own .tlog from another's: an existing --out needs --force."""
    mine = tmp_path / "flight.tlog"
    mine.write_bytes(b"someone else's log")
    code, text = _invoke("export", str(run_dir), "--out", str(mine))
    assert code == 2 and "--force" in text and mine.read_bytes() == b"someone else's log"
    code, text = _invoke("export", str(run_dir), "--out", str(mine), "--force")
    assert code == 0, text
    assert len(read_tlog(mine, ("SET_ATTITUDE_TARGET",))) > 0

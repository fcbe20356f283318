"""A user's mistakes get a clear message and the right exit status, never a traceback (issue 17).

Exit statuses: 2 a bad argument or configuration, 1 the thing could not be done (a port in use,
nothing recorded), 3 no daemon answered / showed up.
"""

from __future__ import annotations

import socket
import time

import pytest

from daemon.cli import main
from tests.proc_helpers import REPO, finish, free_port, sockd

pytestmark = pytest.mark.network


@pytest.mark.parametrize("value", ["-5", "0", "nan", "soon"])
def test_request_timeout_must_be_positive(value, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["request", "status", "--timeout", value])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--timeout" in err and ("> 0" in err or "expected seconds" in err), err
    assert "Traceback" not in err


def test_no_daemon_answered_after_the_timeout_it_names_and_the_endpoint(capsys):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    rc = main(["request", "status", "--connect", endpoint, "--timeout", "1.5"])
    elapsed = time.monotonic() - t0
    assert rc == 3
    err = capsys.readouterr().err
    assert "no daemon answered on sockd/request/status within 1.5 s" in err and endpoint in err, err
    assert 1.5 <= elapsed < 6.0, elapsed


def test_sim_with_no_daemon_says_so_and_exits_3():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = sockd("sim", "--connect", endpoint, "--daemon-timeout", "6")
    t0 = time.monotonic()
    first = proc.stderr.readline()  # the first thing it says
    said_after_s = time.monotonic() - t0
    rc, err = finish(proc, timeout_s=60)
    assert f"no sockd daemon on {endpoint} yet" in first, first + err
    assert said_after_s < 20.0  # ~3 s after the session opened (imports take the rest here)
    assert rc == 3 and "giving up" in err and "Traceback" not in err, err


def test_record_with_no_publisher_says_so_and_writes_no_bag(tmp_path):
    out = tmp_path / "empty.mcap"
    proc = sockd("record", "--out", str(out), "--duration", "4.5", "--connect", f"tcp/127.0.0.1:{free_port()}")
    rc, err = finish(proc, timeout_s=60)
    assert "no messages yet on sockd/camera/top/image" in err, err
    assert rc == 1 and "no bag written" in err and not out.exists(), err


def test_a_bag_named_run_mcap_holds_run_mcap_and_replays(tmp_path):
    import numpy as np

    from schemas import bag, rosmsg

    path = tmp_path / "RUN.mcap"
    img = rosmsg.encode_image(np.zeros((4, 6, 3), np.uint8), stamp_ns=5)
    bag.write_bag(path, [("/sockd/top/image", rosmsg.IMAGE_TYPE, 5, img)])
    assert sorted(p.name for p in path.iterdir()) == ["RUN.mcap", "metadata.yaml"]
    assert [m.t_ns for m in bag.read_bag(path)] == [5]
    assert bag.bag_topics(path)["/sockd/top/image"].count == 1


def test_replay_of_silent_topics_says_they_hold_no_messages(tmp_path, capsys):
    from schemas import bag

    path = tmp_path / "silent.mcap"
    bag.BagRecorder(path, bag.camera_streams(["top"])).close()
    rc = main(["replay", str(path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "camera topics hold no messages" in err and "/sockd/top/image" in err, err
    assert "has no Image" not in err


def test_failed_pair_reason_names_what_was_over_its_tolerance():
    from sim.cell.rules import Rules, pair_misaligned_reason

    rules = Rules(opening_tolerance_m=0.035, place_tolerance_m=0.05)
    both = pair_misaligned_reason(0.218, 0.218, rules)
    assert both == ("ankles not aligned: laid 218 mm from the mate's opening (over the 50 mm tolerance); "
                    "pair grasp 218 mm from the mate's opening (over the 35 mm tolerance); put back")
    grasp_only = pair_misaligned_reason(0.02, 0.04, rules)
    assert grasp_only.startswith("ankles not aligned: pair grasp 40 mm from the mate's opening (over")
    assert "laid 20 mm from the mate's opening (within the 50 mm tolerance)" in grasp_only


@pytest.fixture
def busy_port():
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        yield blocker.getsockname()[1]


def test_daemon_with_its_rerun_port_in_use_exits_1_with_the_reason(busy_port):
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "tests/daemon_proc.py", "--rerun", "serve", "--grpc-port",
                             str(busy_port), "--web-port", "0", "--no-inventory",
                             "--listen", f"tcp/127.0.0.1:{free_port()}"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rc, err = finish(proc, timeout_s=60)
    assert rc == 1, err
    assert f"the Rerun gRPC port 127.0.0.1:{busy_port} is in use" in err and "--grpc-port" in err, err
    assert "Traceback" not in err


def test_run_says_why_the_daemon_did_not_come_up(busy_port, tmp_path):
    proc = sockd("run", "--rerun", "serve", "--web-port", str(busy_port), "--run-dir", str(tmp_path))
    rc, err = finish(proc, timeout_s=120)
    assert rc == 1
    assert "the daemon did not come up: it exited with status 1" in err, err
    assert f"the Rerun web viewer port 127.0.0.1:{busy_port} is in use" in err, err


def test_version_is_printed(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("sockd ") and "unknown" not in out, out


def test_every_help_shows_the_defaults():
    import argparse

    from daemon.cli import build_parser

    parser = build_parser()
    (commands,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    missing = []
    for name, sub in commands.choices.items():
        formatter = sub._get_formatter()
        for action in sub._actions:
            has_default = action.default not in (None, False, [], (), argparse.SUPPRESS)
            if action.option_strings and has_default and action.help:
                if "default" not in formatter._expand_help(action):
                    missing.append(f"{name} {action.option_strings[0]}")
    assert not missing, missing
    text = " ".join(commands.choices["daemon"].format_help().split())
    assert "rerun.grpc_port (serve mode); default: 9876" in text and "default: 'auto'" in text
    assert "(default: 5.0)" in " ".join(commands.choices["request"].format_help().split())

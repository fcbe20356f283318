"""Config: defaults, config.toml, validation messages naming the key, overrides."""

import dataclasses
import math
import tomllib
from pathlib import Path

import pytest

from daemon.node.config import DEFAULTS, ConfigError, apply_overrides, load_config, parse_config

REPO = Path(__file__).resolve().parents[2]


def test_config_toml_documents_exactly_the_embedded_defaults():
    assert load_config(REPO / "config.toml") == parse_config({})
    # every default key appears in the file (and nothing else: parse would refuse it)
    text = tomllib.loads((REPO / "config.toml").read_text())

    def keys(m, prefix=""):
        out = set()
        for k, v in m.items():
            if isinstance(v, dict) and k != "zenoh":
                out |= keys(v, f"{prefix}{k}.")
            else:
                out.add(prefix + k)
        return out

    assert keys(text) == keys(DEFAULTS)


def test_defaults_are_a_working_config():
    cfg = parse_config({})
    assert cfg.network.mode == "peer"
    assert cfg.network.listen == ("tcp/127.0.0.1:7447",)
    top = cfg.camera("top")
    assert top.image_key == "sockd/camera/top/image"
    assert top.compressed_key == "sockd/camera/top/image/compressed"
    assert top.info_key == "sockd/camera/top/camera_info"
    assert top.pose.rpy_rad == (math.pi, 0.0, 0.0)
    assert cfg.rerun.mode == "off"


@pytest.mark.parametrize("mapping, message", [
    ({"cameras": {"top": {"pose": {"xyz_m": [0, 1]}}}}, "cameras.top.pose.xyz_m: expected 3 numbers, got 2"),
    ({"cameras": {"top": {"pose": {"rpy_rad": [0, "a", 0]}}}}, "cameras.top.pose.rpy_rad[1]: expected a finite number"),
    ({"network": {"mode": "router"}}, "network.mode: expected one of peer, client"),
    ({"network": {"listen": ["127.0.0.1:7447"]}}, "network.listen[0]: expected an endpoint"),
    ({"network": {"mode": "client"}}, "network.connect: client mode needs"),
    ({"network": {"zenoh": {"scouting/multicast/enabled": True}}}, "network.zenoh.scouting/multicast/enabled"),
    ({"bogus": 1}, "bogus: unknown key"),
    ({"rerun": {"colour": "red"}}, "rerun.colour: unknown key"),
    ({"cameras": {"top": {"pose": {"xyz_m": [0, 0, 1], "extra": 1}}}}, "cameras.top.pose.extra: unknown key"),
    ({"rerun": {"queue_size": 0}}, "rerun.queue_size: must be >= 1, got 0"),
    ({"rerun": {"queue_size": 2.5}}, "rerun.queue_size: expected an integer"),
    ({"rerun": {"mode": "connect", "connect_url": "http://x"}}, "rerun.connect_url: expected a rerun+http"),
    ({"rerun": {"grpc_port": 9000, "web_port": 9000}}, "rerun.web_port: must differ"),
    ({"perception": {"bunched_threshold": 1.5}}, "perception.bunched_threshold: must be <= 1.0"),
    ({"perception": {"inside_out": "yes"}}, "perception.inside_out: expected true or false"),
    ({"cameras": {"top": {"fallback_px_per_mm": 0}}}, "cameras.top.fallback_px_per_mm: must be > 0.0"),
    ({"cameras": {"top": {"image_key": "/leading/slash"}}}, "cameras.top.image_key: not a valid Zenoh key"),
    ({"cameras": {}}, "cameras: at least one camera"),
    ({"cameras": {"a": {}, "b": {"image_key": "sockd/camera/a/image"}}}, "cameras.b: key 'sockd/camera/a/image'"),
    ({"daemon": {"id": "has space"}}, "daemon.id: may use letters"),
    ({"limits": {"max_request_bytes": True}}, "limits.max_request_bytes: expected an integer"),
])
def test_bad_values_are_refused_naming_the_key(mapping, message):
    with pytest.raises(ConfigError) as info:
        parse_config(mapping)
    assert str(info.value).startswith(message), str(info.value)


def test_camera_tables_take_the_defaults_and_their_own_keys():
    cfg = parse_config({"cameras": {"side": {"image_key": "head_camera/image_raw",
                                             "pose": {"xyz_m": [0.5, 0, 0.8]}}}})
    (side,) = cfg.cameras
    assert side.name == "side"
    assert side.image_key == "head_camera/image_raw"
    assert side.info_key == "sockd/camera/side/camera_info"
    assert side.pose.xyz_m == (0.5, 0.0, 0.8)
    assert side.pose.rpy_rad == (math.pi, 0.0, 0.0)


def test_overrides_win_over_the_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[rerun]\nmode = "save"\nrrd_path = "a.rrd"\n[perception]\nmax_socks = 3\n')
    cfg = load_config(path, {"rerun.rrd_path": "b.rrd", "network.listen": ["tcp/127.0.0.1:1234"],
                             "cameras.top.fallback_px_per_mm": 3.0})
    assert cfg.rerun.mode == "save" and cfg.rerun.rrd_path == "b.rrd"
    assert cfg.perception.max_socks == 3
    assert cfg.network.listen == ("tcp/127.0.0.1:1234",)
    assert cfg.camera("top").fallback_px_per_mm == 3.0


def test_override_into_a_non_table_is_refused():
    with pytest.raises(ConfigError, match="rerun.mode: is not a table"):
        apply_overrides({"rerun": {"mode": "off"}}, {"rerun.mode.x": 1})


def test_missing_and_broken_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[rerun\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_config_is_frozen():
    cfg = parse_config({})
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.rerun.mode = "serve"  # type: ignore[misc]


def test_cli_flags_override(tmp_path):
    import argparse

    from daemon.cli import daemon as service_cli

    parser = argparse.ArgumentParser()
    service_cli.configure_parser(parser)
    args = parser.parse_args(["--rerun", "save", "--rrd", "x.rrd", "--listen", "tcp/127.0.0.1:9", "--mode", "peer",
                              "--set", "perception.max_socks=4", "--set", "cameras.top.pose.xyz_m=[0, 0, 1.5]",
                              "--no-inventory"])
    cfg = load_config(None, service_cli.overrides_from_args(args))
    assert cfg.rerun.mode == "save" and cfg.rerun.rrd_path == "x.rrd"
    assert cfg.network.listen == ("tcp/127.0.0.1:9",)
    assert cfg.perception.max_socks == 4
    assert cfg.camera("top").pose.xyz_m == (0.0, 0.0, 1.5)
    assert cfg.inventory.enabled is False


def test_a_client_listens_only_where_told():
    client = parse_config({"network": {"mode": "client", "connect": ["tcp/127.0.0.1:7000"]}})
    assert client.network.listen == ()
    told = parse_config({"network": {"mode": "client", "connect": ["tcp/127.0.0.1:7000"],
                                     "listen": ["tcp/127.0.0.1:7001"]}})
    assert told.network.listen == ("tcp/127.0.0.1:7001",)
    assert parse_config({}).network.listen == ("tcp/127.0.0.1:7447",)


def test_tls_and_access_control_pass_through_to_the_zenoh_config(tmp_path):
    from schemas import net

    path = tmp_path / "c.toml"
    path.write_text('[network.zenoh]\n"transport/link/tls/root_ca_certificate" = "/etc/sockd/ca.pem"\n'
                    '"access_control" = { enabled = true, default_permission = "deny" }\n')
    cfg = load_config(path)
    conf = net.zenoh_config(mode=cfg.network.mode, listen=cfg.network.listen, extra=dict(cfg.network.zenoh))
    assert conf.get_json("transport/link/tls/root_ca_certificate") == '"/etc/sockd/ca.pem"'
    assert conf.get_json("access_control/enabled") == "true"
    assert conf.get_json("access_control/default_permission") == '"deny"'
    assert conf.get_json("scouting/multicast/enabled") == "false"


@pytest.mark.parametrize("background, preset", [("auto", "auto"), ("green", "green_cloth"),
                                                ("uniform", "uniform"), ("sheet", "sheet")])
def test_each_background_runs_its_segmentation_preset(background, preset, monkeypatch):
    import daemon.perception.segment.core as core
    from daemon.node.pipeline import build_real_stages
    from daemon.perception.segment.options import PRESETS

    config = parse_config({"perception": {"background": background, "inside_out": False,
                                          "fit_model": False, "signatures": False}})
    import daemon.perception.segment.scale as scale

    seen, measured = [], []
    monkeypatch.setattr(core, "segment_socks", lambda rgb, *, px_per_mm, options: seen.append(options) or [])
    monkeypatch.setattr(scale, "estimate_scale",
                        lambda rgb, *, fallback_px_per_mm, segment_options: measured.append(segment_options))
    stages, _ = build_real_stages(config.perception)
    stages.segment(None, px_per_mm=2.0)
    stages.scale(None, fallback_px_per_mm=2.0)
    # the scale is measured on the foreground of the same background model
    assert seen == [PRESETS[preset]] and measured == [PRESETS[preset]]
    with pytest.raises(ConfigError, match="perception.background"):
        parse_config({"perception": {"background": "carpet"}})

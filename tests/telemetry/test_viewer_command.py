"""`mirrorfield viewer`: the rerun command line it runs, the page it prints, and its errors."""

import argparse
import subprocess
import sys
import urllib.parse

import pytest

from services.commands import viewer


def parse(*argv):
    parser = argparse.ArgumentParser()
    viewer.add_arguments(parser, "viewer")
    return parser.parse_args(list(argv))


def test_a_saved_recording_is_served_on_its_own_grpc_port_with_the_layout(tmp_path):
    args = parse("--rrd", str(tmp_path / "run.rrd"), "--bind", "0.0.0.0", "--port", "9123")
    argv = viewer.command(args, 45001, tmp_path / "mirrorfield.rbl")
    assert argv[1:8] == ["--serve-web", "--bind", "0.0.0.0", "--web-viewer-port", "9123", "--hide-welcome-screen",
                         "--port"]
    assert argv[8:] == ["45001", str(tmp_path / "run.rrd"), str(tmp_path / "mirrorfield.rbl")]
    url = viewer.page_url(args, 45001)
    assert url.startswith("http://127.0.0.1:9123/?url=")  # a wildcard bind is opened on this machine
    assert urllib.parse.unquote(url.split("?url=")[1]) == "rerun+http://127.0.0.1:45001/proxy"


def test_the_live_hub_comes_from_the_environment_unless_a_url_is_given(monkeypatch):
    monkeypatch.delenv("MF_RERUN_URL", raising=False)
    monkeypatch.setenv("MF_RERUN_PORT", "17777")
    args = parse()
    assert viewer.command(args, 0)[-1] == "rerun+http://127.0.0.1:17777/proxy"
    assert (args.bind, args.port) == ("127.0.0.1", viewer.DEFAULT_PORT)
    args = parse("--url", "rerun+http://10.0.0.5:9876/proxy")
    assert urllib.parse.unquote(viewer.page_url(args, 0)).endswith("?url=rerun+http://10.0.0.5:9876/proxy")


@pytest.mark.parametrize("port", ["http", "-1", "70000"])
def test_a_bad_port_is_a_usage_error_naming_it(port):
    proc = subprocess.run([sys.executable, "-m", "services.cli", "viewer", "--port", port], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "--port" in proc.stderr and port.lstrip("-") in proc.stderr


def test_a_missing_recording_is_a_one_line_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "services.cli", "viewer", "--rrd", str(tmp_path / "none.rrd")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and proc.stderr.strip() == f"mirrorfield viewer: no recording at {tmp_path}/none.rrd"

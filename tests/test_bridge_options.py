"""The bridge's and the autopilot's options are checked before anything heavy loads: each
bad value is one line naming the option ("Real PX4 in the loop" item 4, the hostile-inputs
issue). The FMU path given does not exist, so an option checked only after the FMU would
fail with the FMU's message instead; no test here sends anything off 127.0.0.1."""

import pytest

from acms_fmu.cli import build_parser, main
from test_inputs import _one_line_error

MISSING_FMU = ["--fmu", "/nonexistent/ACMSPlant.fmu"]


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--speed", "nan"], ["--speed nan", "0.01"]),
        (["--speed", "-1"], ["--speed -1.0"]),
        (["--speed", "1e-4"], ["--speed 0.0001"]),
        (["--speed", "1000"], ["--speed 1000.0"]),
        (["--setpoint-timeout", "nan"], ["--setpoint-timeout nan"]),
        (["--setpoint-timeout", "-1"], ["--setpoint-timeout -1.0"]),
        (["--duration", "nan"], ["--duration nan"]),
        (["--duration", "-1"], ["--duration -1.0"]),
        (["--udp", "300.1.1.1:14550"], ["--udp 300.1.1.1:14550", "not an IPv4 address"]),
        (["--udp", "[::1]:14550"], ["--udp [::1]:14550", "not an IPv4 address"]),
        (["--bind", "300.1.1.1"], ["--bind 300.1.1.1", "not an IPv4 address"]),
        # a broadcast target is refused by this machine's stack without SO_BROADCAST (nothing sent)
        (["--udp", "255.255.255.255:14550"], ["--udp 255.255.255.255:14550 --bind 127.0.0.1", "not reachable"]),
        (["--home", "95,8,400"], ["--home 95,8,400"]),
        (["--home", "47,8,nan"], ["--home 47,8,nan"]),
        (["--home", "47,8"], ["--home 47,8", "LAT,LON,ALT"]),
        (["--tendon-channels", "8,x,10"], ["--tendon-channels"]),
    ],
)
def test_gcs_options_are_refused_before_the_fmu_loads(capsys, argv, needles):
    _one_line_error(capsys, ["bridge", "gcs", *argv, *MISSING_FMU], 2, *needles)


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--lockstep-timeout", "nan"], ["--lockstep-timeout nan"]),
        (["--lockstep-timeout", "-1"], ["--lockstep-timeout -1.0"]),
        (["--lockstep-timeout", "0"], ["--lockstep-timeout 0.0"]),
        (["--sensor-noise", "nan"], ["--sensor-noise nan"]),
        (["--home", "-95,8,400"], ["--home -95,8,400"]),
    ],
)
def test_px4_options_are_refused_before_the_fmu_loads(capsys, argv, needles):
    _one_line_error(capsys, ["bridge", "px4", "--port", "0", *argv, *MISSING_FMU], 2, *needles)


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--duration", "nan"], ["--duration nan"]),
        (["--duration", "-1"], ["--duration -1.0"]),
        (["--port", "70000"], ["--port 70000"]),
        (["--instance", "-1"], ["--instance -1"]),
    ],
)
def test_autopilot_options_are_refused_before_connecting(capsys, argv, needles):
    _one_line_error(capsys, ["autopilot", "helix", *argv], 2, *needles)


@pytest.mark.parametrize("link", ["gcs", "px4"])
def test_home_takes_south_and_west_without_an_equals_sign(capsys, link):
    """argparse took "-33.8,151.2,50" for an option ("expected one argument"); now it is
    --home's value, and the run goes on to the next check (the missing FMU)."""
    args = build_parser().parse_args(["bridge", link, "--home", "-33.8,-151.2,50"])
    assert args.home == "-33.8,-151.2,50"
    port = ["--port", "0"] if link == "px4" else []
    _one_line_error(capsys, ["bridge", link, *port, "--home", "-33.8,151.2,50", *MISSING_FMU], 1, "no such FMU")


def test_gcs_help_documents_home_bind_and_the_speed_range(capsys):
    with pytest.raises(SystemExit):
        main(["bridge", "gcs", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--home -33.86,151.21,40" in out and "--bind ADDRESS" in out and "0.01..100" in out

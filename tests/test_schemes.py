"""The scheme registry (mmt.schemes) and the halves of the registered schemes."""

from __future__ import annotations

import numpy as np
import pytest

from mmt import schemes
from mmt.cli import build_parser
from mmt.core.admittance import AdmittanceConfig
from mmt.core.errors import ConfigError
from mmt.master.virtual_env import VirtualEnvConfig
from mmt.runtime.argparser import UsageError
from mmt.scenarios.config import ScenarioConfig, SweepConfig, scenario_from_dict
from mmt.schemes.base import Desired, MasterOutput, MasterSetup, SlaveSetup
from mmt.slave.command_shaper import CommandShaper
from mmt.slave.contact_guard import ContactGuard, ContactGuardConfig

P0 = (0.5, 0.0, 0.3)
Q0 = (0.0, 1.0, 0.0, 0.0)


def test_registry_names_and_one_line_error() -> None:
    assert {"mmt", "admittance_ff"} <= set(schemes.names())
    assert schemes.get("mmt").name == "mmt"
    with pytest.raises(ConfigError) as err:
        schemes.get("ism")
    msg = str(err.value)
    assert "\n" not in msg and "ism" in msg and all(n in msg for n in schemes.names())
    with pytest.raises(ValueError, match="twice"):
        schemes.register(schemes.get("mmt"))


def test_presets_and_release_policies() -> None:
    mmt, ff = schemes.get("mmt"), schemes.get("admittance_ff")
    assert mmt.admittance_preset == AdmittanceConfig.mmt()
    assert ff.admittance_preset == AdmittanceConfig.baseline()
    assert mmt.brake_waits_for_slave and not ff.brake_waits_for_slave


@pytest.mark.parametrize("name", ["mmt", "admittance_ff"])
def test_each_scheme_builds_both_halves_and_speaks_its_message_types(name: str) -> None:
    sch = schemes.get(name)
    master = sch.master(MasterSetup(0.001, None, VirtualEnvConfig(), P0, Q0))
    assert master.last == MasterOutput(P0, Q0, (0.0,) * 3, (0.0,) * 3, *((0.0,) * 3,) * 3, (0,) * 3)
    out = master.step(None, (), (0.0, 0.0, -1.0), (0.0, 0.0, 0.0))
    assert out.p_W_tip_m[2] < P0[2] and master.last is out  # pushed down, nothing rendered
    cmd = master.command(7, 7, 0.007, out, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0))
    assert isinstance(cmd, sch.command_type) and cmd.tick == 7
    # the node's override: the admittance goes on from the given pose and twist
    master.constrain(out._replace(p_W_tip_m=P0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert master.last.p_W_tip_m == P0 and master.handle.p_W_tip_m == P0
    shaper = CommandShaper(0.001)
    shaper.on_command(cmd, 7)
    guard = ContactGuard(ContactGuardConfig(), 0.001)
    slave = sch.slave(SlaveSetup(0.001, None, P0, Q0, guard, shaper))
    d = slave.desired(8, cmd, None)
    assert isinstance(d, Desired) and d.p_W_tip_m.shape == (3,) and d.quat_W_tool_wxyz.shape == (4,)


def test_scenarios_and_sweeps_are_validated_against_the_registry() -> None:
    with pytest.raises(ConfigError, match=r"controller: unknown 'ism' \(known: "):
        scenario_from_dict({"controller": "ism"}, "x.toml")
    with pytest.raises(ConfigError, match="unknown 'ism'"):
        SweepConfig(controllers=("mmt", "ism"))
    with pytest.raises(ConfigError, match="unknown 'x'"):
        ScenarioConfig().with_overrides(controller="x")
    assert ScenarioConfig().with_overrides(controller="admittance_ff").controller == "admittance_ff"


def test_cli_offers_the_registered_schemes() -> None:
    args = build_parser().parse_args(["run", "paper_session", "--controller", "admittance_ff"])
    assert args.controller == "admittance_ff"
    with pytest.raises(UsageError, match="admittance_ff"):  # the choices are named
        build_parser().parse_args(["run", "paper_session", "--controller", "nope"])
    assert np.all([n in schemes.names() for n in ("mmt", "admittance_ff")])

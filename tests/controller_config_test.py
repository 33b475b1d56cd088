"""The auxiliary law's gains of the dynamic LMPC: the named presets (``auxiliary_gains``),
their scaling to the vehicle, and the refusal of a preset that contradicts
``[controller.gains]``."""

from __future__ import annotations

import numpy as np
import pytest

from auv_lmpc.controller_config import (
    MPC4AMVS_GAINS,
    TUNED_BACKSTEPPING_GAINS,
    auxiliary_gains_preset,
)
from auv_lmpc.guarantees import decay_rate
from auv_lmpc.scenario import load_scenario
from auv_lmpc.scenario_bounds import ScenarioError
from auv_lmpc.vehicle import load_vehicle
from tests.conftest import assert_clean_error, run_scenario_text


def test_the_paper_cases_keep_the_mpc4amvs_gains_and_the_sampled_ones_name_the_certificate():
    falcon = load_vehicle("falcon")
    for name in ("case1", "case2"):
        cfg = load_scenario(name).controller
        assert cfg.auxiliary_gains_name == "mpc4amvs"
        assert cfg.vehicle_gains(falcon) == MPC4AMVS_GAINS
    for name in ("case1-sampled", "case2-sampled"):
        sc = load_scenario(name)
        assert sc.controller.auxiliary_gains_name == "certificate"
        assert sc.build_controller().law.gains == TUNED_BACKSTEPPING_GAINS  # Falcon: unscaled


def test_the_certificate_gains_scale_with_the_inertia_and_raise_the_decay_rate():
    """On the BlueROV2 Kp, Kd are the Falcon's times M_i / M_i,Falcon (Lambda, a rate,
    unchanged), so the closed-loop rates of the baseline carry over; gamma (3.8) rises
    from the MPC4AMVs gains' 0.048 1/s to 1 1/s (Lambda's) on both vehicles."""
    falcon, rov = load_vehicle("falcon"), load_vehicle("bluerov2")
    g = auxiliary_gains_preset("certificate", rov)
    ratio = np.asarray(rov.M_diag) / np.asarray(falcon.M_diag)
    assert np.allclose(g.Kp, np.asarray(TUNED_BACKSTEPPING_GAINS.Kp) * ratio, rtol=1e-12)
    assert np.allclose(g.Kd, np.asarray(TUNED_BACKSTEPPING_GAINS.Kd) * ratio, rtol=1e-12)
    assert g.Lambda == (1.0, 1.0, 1.0)
    assert auxiliary_gains_preset("mpc4amvs", rov) == MPC4AMVS_GAINS  # as published
    for params in (falcon, rov):
        slow = decay_rate(params, MPC4AMVS_GAINS)
        assert slow < 0.07
        assert decay_rate(params, auxiliary_gains_preset("certificate", params)) == 1.0
    sc = load_scenario("bluerov2-case1").replace(**{"controller.auxiliary_gains": "certificate"})
    assert sc.build_controller().law.gains == g


def test_a_preset_never_conflicts_silently_with_explicit_gains(tmp_path):
    """A preset with other [controller.gains] is refused, naming both fields (exit 2 from
    the CLI); the same gains as the preset's, 'custom' with gains, and the resolved
    scenario file (name and gains written out) all load."""
    base = load_scenario("case1")
    conflict = base.replace(
        **{"controller.auxiliary_gains": "certificate", "controller.gains": {"Kp": [2, 2, 2]}}
    )
    with pytest.raises(ScenarioError, match="auxiliary_gains = 'certificate'.*controller.gains"):
        conflict.build_controller()
    with pytest.raises(ScenarioError, match="'custom' needs a \\[controller.gains\\]"):
        base.replace(**{"controller.auxiliary_gains": "custom"}).build_controller()
    same = base.replace(
        **{
            "controller.auxiliary_gains": "certificate",
            "controller.gains": TUNED_BACKSTEPPING_GAINS.model_dump(mode="json"),
        }
    )
    assert same.build_controller().law.gains == TUNED_BACKSTEPPING_GAINS
    custom = base.replace(**{"controller.gains": {"Kp": [5, 5, 5]}})
    assert custom.controller.auxiliary_gains_name == "custom"
    resolved = load_scenario(load_scenario("case2-sampled").resolved_toml())
    assert resolved.controller.auxiliary_gains == "certificate"
    assert resolved.controller.gains == TUNED_BACKSTEPPING_GAINS
    text = (
        load_scenario("case1")
        .replace(**{"duration": 0.2})
        .resolved_toml()
        .replace('auxiliary_gains = "mpc4amvs"', 'auxiliary_gains = "certificate"')
    )
    code, output = run_scenario_text(tmp_path, text)
    assert_clean_error(code, output, "controller.auxiliary_gains", "[controller.gains]")
    code, output = run_scenario_text(
        tmp_path, text.replace('auxiliary_gains = "certificate"', 'auxiliary_gains = "best"')
    )
    assert_clean_error(code, output, "auxiliary_gains", "mpc4amvs")

"""The loop generator's own contract: stages, refused literals, a traceback that shows the line,
``--debug`` writing the source beside the run file."""

from __future__ import annotations

import subprocess
import sys
import traceback
from pathlib import Path

import numpy as np
import pytest

from ieap_rt.errors import DesignError
from ieap_rt.experiment_config import RealtimeConfig
from ieap_rt.rt import loop as L
from ieap_rt.shm.ring import CHANNELS, Ring

from ._plans import make_plan

REPO = Path(__file__).resolve().parents[2]


def test_plan_spin_default_is_the_configs():
    _, _, plan = make_plan("ipmc2")
    assert plan.spin_ns == int(RealtimeConfig().spin_us * 1000)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_controller_coefficient_is_refused_by_name(bad):
    _, _, plan = make_plan("ipmc2")
    A, B, C, D = (x.copy() for x in plan.ctrl)
    C[0, 0] = bad
    m, lab, plan = make_plan("ipmc2", ctrl=(A, B, C, D))
    with pytest.raises(DesignError, match=r"loop generation: controller: C\[0,0\] is .*not a finite number"):
        L.build_loop(plan)


@pytest.mark.parametrize("field,name", [("u_max_v", "u_max_v"), ("laser_offset_v", "laser_offset_v"),
                                        ("laser_range_m", "laser_range_m"), ("dt_s", "dt_s")])
def test_non_finite_scalar_literal_is_refused_by_name(field, name):
    _, _, plan = make_plan("ipmc2", **{field: float("nan")})
    with pytest.raises(DesignError, match=rf"loop generation: {name} is nan, not a finite number"):
        L.generate(plan)


def test_non_finite_estimator_is_refused_by_name():
    _, _, plan = make_plan("ipmc2")
    A, B, C, D = (x.copy() for x in plan.est)
    B[1, 0] = np.inf
    _, _, plan = make_plan("ipmc2", est=(A, B, C, D))
    with pytest.raises(DesignError, match=r"estimator: B\[\d+,0\] is inf"):
        L.generate(plan)


def test_unknown_kinds_are_refused():
    _, _, plan = make_plan("ipmc2", controller_stage="nope")
    with pytest.raises(DesignError, match="no emitter for controller stage 'nope'"):
        L.generate(plan)
    _, _, plan = make_plan("ipmc2", estimator_stage="nope")
    with pytest.raises(DesignError, match="no emitter for estimator stage 'nope'"):
        L.generate(plan)


def test_estimator_may_not_feed_through_a_later_input():
    """The applied voltage is known only after the write: a D on it cannot be generated."""
    _, _, plan = make_plan("ipmc2")
    A, B, C, D = plan.est
    n = A.shape[0]
    est = (A, np.hstack([B, np.ones((n, 1))]), C, np.array([[float(D[0, 0]), 1.0]]))
    _, _, plan = make_plan("ipmc2", est=est, est_inputs=("sensor", "u_applied"))
    with pytest.raises(DesignError, match="feeds through us"):
        L.generate(plan)
    # without the feedthrough the applied voltage drives the state update, after the write
    est = (A, np.hstack([B, np.ones((n, 1))]), C, D[:, :1].reshape(1, 1) @ np.array([[1.0, 0.0]]))
    _, _, plan = make_plan("ipmc2", est=est, est_inputs=("sensor", "u_applied"))
    src = L.generate(plan)
    write_at = src.index("write(")
    assert "(us)" in src[write_at:] and "(us)" not in src[:write_at]


def test_a_stage_can_be_added_and_records_every_channel():
    """A stage added to STAGES changes the source through the generator's variables only."""
    def prefilter(g):  # r_f = r / 2, recorded as ref_m
        g.add_line(f"rf = 0.5 * {g.var['ref']}")
        g.var["ref"] = "rf"

    stages = list(L.STAGES)
    stages.insert(stages.index(L.stage_reference) + 1, prefilter)
    _, _, plan = make_plan("ipmc2")
    src = L.generate(plan, stages=tuple(stages))
    assert "e = rf - fb" in src
    pack = next(line for line in src.splitlines() if "pack(buf" in line)
    assert pack.count(",") == len(CHANNELS) + 1 and ", rf, " in pack


def test_traceback_from_the_loop_shows_the_generated_line(monkeypatch):
    m, lab, plan = make_plan("ipmc2", n=100)
    fn, src = L.build_loop(plan)

    class Broken:
        def read(self):
            return [0.0, 0.0]  # one channel short: raw[2] fails inside the generated loop

        def write(self, v):
            pass

        def wait(self):
            return False

    with pytest.raises(IndexError) as info:
        L.run_plan(fn, plan, Broken(), Ring(1024))
    text = "".join(traceback.format_exception(info.value))
    assert "<ieap_rt loop " in text
    assert "i_act = raw[2]" in text  # the line itself, from linecache


def test_debug_writes_the_loop_source_beside_the_run_file(tmp_path):
    import yaml

    cfg = yaml.safe_load((REPO / "configs" / "hinf_ipmc2.yaml").read_text())
    cfg["reference"]["start_s"] = 0.05  # within the short run
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    p = subprocess.run([sys.executable, "-m", "ieap_rt.cli", "run", str(tmp_path / "c.yaml"),
                        "--sim", "--no-realtime", "--duration", "0.2", "--out", str(tmp_path), "--debug"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    runs = list(tmp_path.glob("*.h5"))
    srcs = list(tmp_path.glob("*.loop.py"))
    assert len(runs) == 1 and len(srcs) == 1
    assert srcs[0].name == runs[0].stem + ".loop.py"
    text = srcs[0].read_text()
    compile(text, str(srcs[0]), "exec")
    assert text.startswith("def _loop(") and "write(us * " in text


def test_the_loop_runs_the_observer_without_its_decoupled_fast_state():
    """ipmc2's observer has 8 states, one of them (the electrical fast pole, z ~ 0) with no weight on
    the estimate: the generated loop carries 7 (the dlsim tests hold it to the full filter)."""
    import re

    from ieap_rt import materials
    from ieap_rt.design.estimators.observer import ObserverConfig, observer_estimator

    est = observer_estimator(materials.load("ipmc2"), 1e-4, ObserverConfig())
    assert est.A.shape[0] == 8
    _, _, plan = make_plan("ipmc2", feedback="ieap", est=est.abcd, est_inputs=est.inputs)
    _, src = L.build_loop(plan)
    assert len(set(re.findall(r"\bxq(\d+) = 0\.0", src))) == 7


def test_a_laser_offset_is_taken_off_the_reading():
    """The rig's laser reads an offset at zero deflection (rig.py's example: 0.12 V): the same run
    with the sim's laser offset and the plan's equal records the same tip as with none."""
    import dataclasses

    from ieap_rt.shm.ring import CH

    from ._plans import make_sim

    tips = []
    for off in (0.0, 0.12):
        m, lab, plan = make_plan("ipmc2", n=2000, laser_offset_v=off, laser_range_m=None)
        be = make_sim(m, dataclasses.replace(lab, laser_offset_v=off), profile="ideal")
        ring = Ring(4096)
        fn, src = L.build_loop(plan)
        L.run_plan(fn, plan, be, ring)
        tips.append(ring.data[:1900, CH["laser_m"]].copy())
    assert np.max(np.abs(tips[0])) > 1e-4
    assert np.max(np.abs(tips[1] - tips[0])) < 1e-12

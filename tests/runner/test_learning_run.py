"""Learning across periods in a whole run: the config's refusals, the real loop and its supervisor, and
the learned table's round trip through the run file into a later run (checked against the file's own
per-sample record, read with h5py)."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from ieap_rt.datalog.learned import read_learned_table
from ieap_rt.errors import ConfigError
from ieap_rt.experiment_config import load_experiment
from ieap_rt.runner import learner as LR
from ieap_rt.rt.setup import replace_plan
from ieap_rt.runner.run import prepare_run, run_experiment
from ieap_rt.shm.ring import FLAG_WATCHDOG, H_LOOP_PID, H_WRITE

REPO = Path(__file__).resolve().parents[2]
CONTROLLER = yaml.safe_load((REPO / "configs" / "hinf_ipmc2.yaml").read_text())["controller"]


def _config(tmp_path: Path, name: str = "learn", **changes) -> Path:
    data = {
        "material": "ipmc2", "feedback": "laser", "controller": CONTROLLER, "duration_s": 8.0,
        "reference": {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": 3.0, "start_s": 0.1},
        "feedforward": {"learning": True}, "backend": {"driver": "nidaq"},
        # the design model's plant, exactly, but 20 % more gain: what learning has to correct
        "sim": {"profile": "ideal", "mismatch": {"gain": 1.2}},
    }
    for key, value in changes.items():
        node = data
        *parts, last = key.split(".")
        for part in parts:
            node = node.setdefault(part, {})
        node[last] = value
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("reference,problem", [
    ({"kind": "step", "amplitude_mm": 1.0}, "not a step reference"),
    ({"kind": "random", "band_hz": [0.1, 2.0], "peak_mm": 1.0}, "not a random reference without period_s"),
])
def test_learning_needs_a_periodic_reference(tmp_path, reference, problem):
    p = _config(tmp_path, reference=reference)
    with pytest.raises(ConfigError) as exc:
        load_experiment(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}: feedforward.learning: needs a periodic reference") and problem in msg
    assert "\n" not in msg


def test_a_learning_period_must_fit_twice_in_the_ring(tmp_path):
    p = _config(tmp_path, reference={"kind": "random", "band_hz": [0.1, 2.0], "peak_mm": 1.0, "period_s": 12.0},
                duration_s=30.0, **{"record.ring_s": 20.0})
    with pytest.raises(ConfigError, match=r"feedforward.learning: a period of 12 s must fit twice in "
                                          r"record.ring_s \(20 s\)") as exc:
        load_experiment(p)
    assert "\n" not in str(exc.value)
    load_experiment(_config(tmp_path, "roomy", reference={"kind": "random", "band_hz": [0.1, 2.0], "peak_mm": 1.0,
                                                          "period_s": 12.0}, duration_s=30.0, **{"record.ring_s": 24.0}))


def test_a_run_too_short_for_a_learned_table_to_play_is_refused_at_check_and_run(tmp_path, capsys):
    """A 3 Hz sine (3333 samples a period) from 0.1 s: the feedforward's head is 1000 samples of rest and
    whole cycles until Q's start has died (its delay ~19 ms x 40: 3 cycles), then a period is learned
    from, the next plays while the update is computed (the one-period latency), the third plays the learned
    table, and the end ramp follows: a run shorter than that learned nothing and said 'learning: 0
    periods (), gain now nan'. Refused in one line, exit 2, by `check` and by `run`."""
    from ieap_rt import cli

    p = _config(tmp_path, duration_s=2.0)
    for argv in (["check", str(p)], ["run", str(p), "--sim", "--no-record"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "feedforward.learning: a run of 2 s ends before a learned table plays" in err[0], err
        need = float(err[0].split("the end ramp: ")[1].split(" s)")[0])
    # as long as it says: a learned table plays a whole period, and that period is judged (not 'not used')
    _, res = _run(_config(tmp_path, "long_enough", duration_s=need), tmp_path / "a")
    assert res.completed, res.reason
    with h5py.File(res.path, "r") as f:
        played = [(int(t), int(v)) for t, v in zip(f["learning"]["table_id"][:], f["learning"]["verdict"][:])]
    assert any(t >= 1 and v != LR.NOT_USED for t, v in played), played


def _learned_file(path: Path, prep, table: np.ndarray) -> Path:
    """A run file holding what `feedforward.initial_table` reads: the /learning group (its table and key) and
    the run's controller matrices (datalog/learned.py's layout), written here with h5py."""
    with h5py.File(path, "w", libver="latest") as f:
        g = f.create_group("learning")
        g["table_v"] = table
        g.attrs["key"] = json.dumps(LR.learning_key(prep))
        c = f.create_group("controller")
        for k, m in zip("ABCD", (prep.controller.A, prep.controller.B, prep.controller.C, prep.controller.D)):
            c[k] = np.asarray(m, float)
    return path


def test_a_table_learned_on_another_material_of_the_same_name_is_refused(tmp_path):
    """The material is the model the feedforward and the learning filter are built from: a file named
    ipmc2 with another damping ratio (a fixed-structure controller: the same matrices) learned another
    table. It was accepted (only the name was compared); refused in one line naming the value."""
    from ieap_rt.materials import path_of

    prep = prepare_run(load_experiment(_config(tmp_path)), sim=True, seed=1, realtime=False)
    learned = _learned_file(tmp_path / "learned.h5", prep, prep.learning.model_cycle * 0.9)
    same = _config(tmp_path, "same", **{"feedforward.initial_table": str(learned)})
    seeded = prepare_run(load_experiment(same), sim=True, seed=1, realtime=False)
    np.testing.assert_array_equal(seeded.learning.first_cycle, prep.learning.model_cycle * 0.9)
    other = tmp_path / "ipmc2_wetter.yaml"
    other.write_text(path_of("ipmc2").read_text().replace("damping_ratio:              0.1 ",
                                                          "damping_ratio:              0.12"))
    assert "damping_ratio:              0.12" in other.read_text()
    cfg = _config(tmp_path, "other", material=str(other), **{"feedforward.initial_table": str(learned)})
    with pytest.raises(ConfigError) as exc:
        prepare_run(load_experiment(cfg), sim=True, seed=1, realtime=False)
    msg = str(exc.value)
    assert "\n" not in msg and "was learned with material_values.damping_ratio 0.1 (this run: 0.12)" in msg, msg


def _run(cfg_path: Path, out: Path, seed: int = 1):
    prep = prepare_run(load_experiment(cfg_path), sim=True, seed=seed, realtime=False)
    return prep, run_experiment(prep, out_dir=out, live=False)


def _periods(path: Path):
    """Per period, from the run file's samples (independent of the learner's own record)."""
    with h5py.File(path, "r") as f:
        g = f["learning"]
        n = json.loads(g.attrs["key"])["period_samples"]
        k0 = g["start_sample"][:]
        ref, laser, uff = (f["samples"][c][:] for c in ("ref_raw_m", "laser_m", "u_ff_v"))
        rows = [(np.sqrt(np.mean((ref[k:k + n] - laser[k:k + n]) ** 2)), uff[k:k + n]) for k in k0 if k + n <= ref.size]
        return g, rows, {k: g[k][:] for k in g}, dict(g.attrs)


@pytest.mark.slow
def test_learning_in_a_run_and_its_table_seeds_the_next(tmp_path):
    cfg = _config(tmp_path)
    prep, res = _run(cfg, tmp_path / "a")
    assert res.completed, res.reason
    assert res.learning.startswith("learning: ")
    _, rows, ds, attrs = _periods(res.path)
    rms = np.array([r for r, _ in rows])
    amp = 1e-3
    # the model's feedforward leaves the 20 % gain error (~ S x 0.2 of the amplitude at 3 Hz); learning removes
    # it. Free-running, the learner holds the loop in step: every period teaches (but one with the end ramp in it)
    assert len(rows) >= 18
    assert rms[1] > 0.1 * amp
    assert rms[-4:].min() < 0.004 * amp
    verdicts = ds["verdict"][:len(rows)].tolist()
    assert _all_learned(verdicts)
    np.testing.assert_allclose(ds["rms_laser_m"][:len(rows)], rms, rtol=1e-12)
    # the recorded table is one the loop played: the u_ff_v of a period that played it, sample for sample
    good = ds["table_v"]
    played = [i for i, t in enumerate(ds["table_id"][:len(rows)]) if t == attrs["good_table_id"]]
    assert played
    np.testing.assert_array_equal(rows[played[-1]][1], good)
    lt = read_learned_table(res.path)
    np.testing.assert_array_equal(lt.table_v, good)
    # the curve's c is learned beside it (a sine is odd): recorded per period, the good table's with it
    assert attrs["curve"].startswith("curve: u = v + c (1 - Q)[v^3]")
    assert lt.curve_c == attrs["good_curve_c"] == ds["curve_c"][played[-1]]
    assert lt.linear_v is not None and lt.linear_v.shape == good.shape
    # a later run of the same config, longer, starts from it: its first cycle plays the table, and is as good
    seeded = _config(tmp_path, "learn", **{"feedforward.initial_table": str(res.path), "duration_s": 4.0})
    prep2, res2 = _run(seeded, tmp_path / "b", seed=2)
    assert res2.completed
    _, rows2, ds2, _ = _periods(res2.path)
    np.testing.assert_array_equal(rows2[0][1], good)
    assert ds2["verdict"][0] == LR.NOT_USED  # the jump from the model's head to the table: a transient
    assert ds2["curve_c"][0] == lt.curve_c  # its curve's c, taken back from the file with the table before it
    assert min(r for r, _ in rows2[1:4]) < 0.004 * amp < 0.05 * rms[1]  # as learned, not as the model's (rms[1])
    # a file whose curve does not go with its table (a c beyond what its table allows) is refused in one line
    import shutil

    bad = tmp_path / "bad_c.h5"
    shutil.copy(res.path, bad)
    with h5py.File(bad, "r+") as f:
        f["learning"].attrs["good_curve_c"] = 1e6
    crafted = _config(tmp_path, "learn", **{"feedforward.initial_table": str(bad)})
    with pytest.raises(ConfigError) as exc:
        prepare_run(load_experiment(crafted), sim=True, seed=1, realtime=False)
    assert str(exc.value) == (f"{crafted}: feedforward.initial_table: {bad}: its curve (c 1e+06 per V^2, table_linear_v) "
                              "does not go with its table: the file is damaged")
    # a table learned for another reference is refused in one line, naming the key and the difference
    other = _config(tmp_path, "learn", **{"feedforward.initial_table": str(res.path), "reference.frequency_hz": 2.0})
    with pytest.raises(ConfigError) as exc:
        prepare_run(load_experiment(other), sim=True, seed=1, realtime=False)
    msg = str(exc.value)
    assert msg.startswith(f"{other}: feedforward.initial_table: {res.path} was learned with reference.frequency_hz 3.0")
    assert "(this run: 2.0)" in msg and "\n" not in msg


@pytest.mark.slow
def test_a_run_whose_learning_reaches_the_limit_goes_back(tmp_path):
    """The real loop: a plant 15 % weaker than the model behind a 3.3 V limit that its 3 Hz sine needs
    more than (the model's table needs ~3.05 V, the plant ~3.6 V). Learning raises the table until
    the command reaches the limit; that period does not teach: the last good table plays again, the
    gain is halved, and the run completes (no saturation watchdog: the limit is reached at the peaks)."""
    cfg = _config(tmp_path, "limit", u_max_v=3.3, duration_s=6.0, **{"sim.mismatch": {"gain": 0.85},
                                                                      "feedforward.accept_saturation": True})
    prep, res = _run(cfg, tmp_path / "c")
    assert res.completed, res.reason
    _, rows, ds, _ = _periods(res.path)
    v = ds["verdict"].tolist()
    assert LR.SATURATED in v
    i = v.index(LR.SATURATED)
    with h5py.File(res.path, "r") as f:  # the period was flagged at the limit by the loop itself
        k0, n = int(ds["start_sample"][i]), len(rows[0][1])
        assert np.any(f["samples/flags"][k0:k0 + n] & 1)
        assert not np.any(f["samples/flags"][int(ds["start_sample"][0]):k0] & 1)
    assert ds["gain"][i] == pytest.approx(0.5 * LR.GAIN_CUT) and ds["gain"][i - 1] == pytest.approx(0.5)
    assert v[i + 1] == LR.SUPERSEDED  # the table queued behind it was learned with the old gain
    assert ds["table_id"][i + 2] in ds["table_id"][:i]  # back to a table played before the limit
    np.testing.assert_array_equal(rows[i + 2][1], rows[list(ds["table_id"]).index(ds["table_id"][i + 2])][1])


def _all_learned(verdicts: list[int]) -> bool:
    """Every period learned, but the last if the run's end ramp is in it."""
    return verdicts[:-1] == [LR.LEARNED] * (len(verdicts) - 1) and verdicts[-1] in (LR.LEARNED, LR.NOT_USED)


def _record(path: Path) -> tuple[dict, dict]:
    """The run file's /learning datasets and the samples that do not time the loop."""
    with h5py.File(path, "r") as f:
        learning = {k: f["learning"][k][:] for k in f["learning"]}
        samples = {c: f["samples"][c][:] for c in ("ref_raw_m", "laser_m", "u_v", "u_ff_v", "flags")}
    return learning, samples


@pytest.mark.slow
def test_a_free_running_run_learns_the_same_however_slow_its_learner(tmp_path, monkeypatch):
    """The same seed, once as fast as the machine runs and once with the learner slowed by 60 ms a period
    (injected: longer than the guardian's 40 ms timeout, and than a free-running period of ~12 ms), gives
    the same tables, per-period record and samples: the loop waited for the learner at each boundary,
    beating (the guardian did not act)."""
    cfg = _config(tmp_path, duration_s=4.0)
    _, fast = _run(cfg, tmp_path / "fast")
    real = LR.Learner._period
    slowed: list[int] = []

    def slow_period(self, p, newest):
        slowed.append(p)
        time.sleep(0.06)
        return real(self, p, newest)

    monkeypatch.setattr(LR.Learner, "_period", slow_period)
    _, slow = _run(cfg, tmp_path / "slow")
    assert fast.completed and slow.completed, (fast.reason, slow.reason)
    (la, sa), (lb, sb) = _record(fast.path), _record(slow.path)
    assert len(slowed) == len(la["verdict"]) >= 6
    assert sorted(la) == sorted(lb)
    for k in la:
        np.testing.assert_array_equal(la[k], lb[k], err_msg=k)
    for c in sa:
        np.testing.assert_array_equal(sa[c], sb[c], err_msg=c)
    assert _all_learned(la["verdict"].tolist())
    with h5py.File(slow.path, "r") as f:
        assert "guardian" not in f.attrs


def test_a_learner_that_never_answers_ends_the_run_in_a_recorded_safe_stop(tmp_path, monkeypatch):
    """The loop waits for it boundedly (``hold_s``, here 0.3 s), then ramps to 0 V and ends
    ``error:learner-stalled``, recorded in the run file; the guardian did not take the wait for a hang."""
    monkeypatch.setattr(LR.Learner, "poll", lambda self, final=False: None)  # holds the loop, never answers
    prep = prepare_run(load_experiment(_config(tmp_path, duration_s=4.0)), sim=True, seed=1, realtime=False)
    prep = replace_plan(prep, hold_s=0.3)
    res = run_experiment(prep, out_dir=tmp_path / "d", live=False)
    assert res.reason == "error:learner-stalled" and res.exit_code == 1
    n = prep.plan.ff.n
    head = len(prep.plan.ref_head)
    with h5py.File(res.path, "r") as f:
        assert f.attrs["end_reason"] == "error:learner-stalled" and "guardian" not in f.attrs
        u = f["samples/u_v"][:]
        flags = f["samples/flags"][:].astype(int)
    assert u.size == head + 2 * n + prep.plan.ramp_n and u[-1] == 0.0  # stopped at the first boundary it waited at
    assert np.all(flags[head + 2 * n:] & FLAG_WATCHDOG) and not np.any(flags[:head + 2 * n] & FLAG_WATCHDOG)


def test_a_loop_stopped_while_it_waits_for_the_learner_is_still_the_guardians(tmp_path, monkeypatch):
    """The wait beats the heartbeat, so a loop SIGSTOPped in it stops beating: the guardian acts as for
    any stopped loop (it kills it, stops the output, records why) long before the wait's own bound."""
    stopped: list[int] = []

    def poll(self, final=False):  # never answers; stops the loop once it waits at the first boundary that needs an answer
        h = self.ring.header
        if not stopped and int(h[H_WRITE]) >= self.head_n + 2 * self.n:
            stopped.append(int(h[H_LOOP_PID]))
            os.kill(stopped[0], signal.SIGSTOP)

    monkeypatch.setattr(LR.Learner, "poll", poll)
    prep = prepare_run(load_experiment(_config(tmp_path, duration_s=4.0)), sim=True, seed=1, realtime=False)
    t0 = time.monotonic()
    res = run_experiment(prep, out_dir=tmp_path / "e", live=False)
    assert stopped and res.reason == "error:guardian: loop stopped (SIGSTOP or a debugger)"
    assert time.monotonic() - t0 < prep.plan.hold_s  # the guardian's verdict, not the wait's bound
    with h5py.File(res.path, "r") as f:
        assert f.attrs["guardian"].startswith("loop stopped (SIGSTOP or a debugger): killed the loop")


def _curved_file(path: Path, prep, curve_c: float, linear: float = 1.0) -> Path:
    """:func:`_learned_file` of the model's cycle as a run that learned with the curve writes it: its table
    before the curve beside it (``linear`` times the cycle), and the curve's ``curve_c``."""
    cycle = prep.plan.ff.active_cycle()
    _learned_file(path, prep, cycle)
    with h5py.File(path, "a") as f:
        f["learning"]["table_linear_v"] = linear * cycle
        f["learning"].attrs["good_curve_c"] = curve_c
    return path

def test_a_table_learned_with_the_curve_does_not_seed_a_run_without_it(tmp_path):
    """A run that does not learn the curve would build on the table before the curve and play it without
    the curve (its harmonics gone in the first step): refused in one line; with the curve learned it seeds
    the run, its c with it."""
    base = prepare_run(load_experiment(_config(tmp_path)), sim=True, seed=1, realtime=False)
    table = tmp_path / "curved.h5"
    _curved_file(table, base, 0.01)
    off = _config(tmp_path, "off", **{"feedforward.initial_table": str(table), "feedforward.learning_curve": False})
    with pytest.raises(ConfigError) as exc:
        prepare_run(load_experiment(off), sim=True, seed=1, realtime=False)
    assert str(exc.value) == (f"{off}: feedforward.initial_table: {table} was learned with the actuator's curve (c 0.01 "
                              "per V^2), which this run does not learn (learning_curve is false): its first learned "
                              "table would drop the curve; set learning_curve: true, or start from a run learned with "
                              "learning_curve: false")
    on = _config(tmp_path, "on", **{"feedforward.initial_table": str(table)})
    prep = prepare_run(load_experiment(on), sim=True, seed=1, realtime=False)
    assert prep.learning is not None and prep.learning.curve is not None and prep.learning.first_c == 0.01
    # a table learned without the curve (c 0) seeds a run without it as before
    _curved_file(table, base, 0.0)
    assert prepare_run(load_experiment(off), sim=True, seed=1, realtime=False).learning.first_c == 0.0


def test_a_table_before_the_curve_that_does_not_make_the_table_is_refused(tmp_path):
    """table_v = v + c B[v^3], |B| <= 1: the two differ by at most |c| ||v^3|| (Parseval). A file whose v is half
    its table (c 0.01: its cube's part at most 0.01 x 27 V^3 at a 3 V peak) was accepted, and its learner built on
    a table that was never played; refused in one line. The file's own v (linear 1, c 0.01) passes."""
    base = prepare_run(load_experiment(_config(tmp_path)), sim=True, seed=1, realtime=False)
    table = _curved_file(tmp_path / "half.h5", base, 0.01, linear=0.5)
    cfg = _config(tmp_path, "seeded", **{"feedforward.initial_table": str(table)})
    with pytest.raises(ConfigError) as exc:
        prepare_run(load_experiment(cfg), sim=True, seed=1, realtime=False)
    assert str(exc.value) == (f"{cfg}: feedforward.initial_table: {table}: its curve (c 0.01 per V^2, table_linear_v) "
                              "does not go with its table: the file is damaged")
    _curved_file(table, base, 0.01)
    assert prepare_run(load_experiment(cfg), sim=True, seed=1, realtime=False).learning.first_c == 0.01

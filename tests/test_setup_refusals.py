"""Configs that cannot give a meaningful run are refused before anything starts, by `check` and by
`run` alike, in one line naming the file and the key: signals that never start or do not fit the
run, tables too large to build, references beyond the laser's range, overrides that would pass what
the file could not, and keys that have no effect where they are written."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from ieap_rt.cli import main
from ieap_rt.references import MAX_TABLE_SAMPLES

REPO = Path(__file__).resolve().parents[1]
#: the shipped robust controller of ipmc2 (configs/hinf_ipmc2.yaml): built, not synthesized, so fast
STRUCTURED = yaml.safe_load((REPO / "configs" / "hinf_ipmc2.yaml").read_text())["controller"]
KIND = STRUCTURED["type"]


def _config(tmp_path, name: str = "x", **sections) -> str:
    data = {"material": "ipmc2", "controller": STRUCTURED, "duration_s": 15, **sections}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data))
    return str(p)


def _open_loop(**open_loop) -> dict:
    return {"type": "open_loop", "open_loop": open_loop}


def _exit(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code)


def _refused(capsys, argv: list[str], *needles: str) -> str:
    code = _exit(argv)
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and err.startswith("ieap-rt: error: "), err
    for n in needles:
        assert n in err, err
    return err


#: (sections of the config, key the refusal names, a word of its cause). Each is refused by check,
#: and by run --sim with the same line, before the loop starts.
CORPUS = {
    # a reference that never starts within the run, or shows no period in it
    "step_after_end": ({"reference": {"kind": "step", "start_s": 100}}, "reference.start_s", "never start"),
    "step_at_end": ({"reference": {"kind": "step", "start_s": 15}}, "reference.start_s", "never start"),
    "step_at_1e9": ({"reference": {"kind": "step", "start_s": 1e9}}, "reference.start_s", "never start"),
    "sine_after_end": ({"reference": {"kind": "sine", "frequency_hz": 1, "start_s": 20}}, "reference.start_s",
                       "never start"),
    "sine_period_after_start": ({"reference": {"kind": "sine", "frequency_hz": 0.1, "start_s": 10}},
                                "reference.frequency_hz", "after its start"),
    "sine_near_nyquist": ({"reference": {"kind": "sine", "frequency_hz": 4999}}, "reference.frequency_hz", "Nyquist"),
    # signals too slow or too long to play
    "sine_1e-7": ({"reference": {"kind": "sine", "frequency_hz": 1e-7}}, "reference.frequency_hz", "table"),
    "random_period_longer": ({"reference": {"kind": "random", "peak_mm": 0.5, "period_s": 1000}},
                             "reference.period_s", "longer than the run"),
    "random_table_too_long": ({"reference": {"kind": "random", "peak_mm": 0.5}, "duration_s": 3600},
                              "reference.period_s", "table"),
    "random_band_to_nyquist": ({"reference": {"kind": "random", "peak_mm": 0.5, "band_hz": [0.1, 5000]}},
                               "reference.band_hz", "Nyquist"),
    "ol_sine_1e-7": ({"controller": _open_loop(signal="sine", amplitude_v=1, frequency_hz=1e-7)},
                     "controller.open_loop.frequency_hz", "table"),
    "ol_sine_at_nyquist": ({"controller": _open_loop(signal="sine", amplitude_v=1, frequency_hz=5000)},
                           "controller.open_loop.frequency_hz", "Nyquist"),
    "ol_sine_above_nyquist": ({"controller": _open_loop(signal="sine", amplitude_v=1, frequency_hz=7000)},
                              "controller.open_loop.frequency_hz", "Nyquist"),
    "ol_multisine_1e-9": ({"controller": _open_loop(signal="multisine", amplitude_v=1, frequencies_hz=[1e-9, 2e-9])},
                          "controller.open_loop.frequencies_hz", "table"),
    "ol_multisine_slow_base": ({"controller": _open_loop(signal="multisine", amplitude_v=1, frequencies_hz=[1, 2],
                                                         base_hz=0.001)},
                               "controller.open_loop.base_hz", "does not fit in the run"),
    "ol_multisine_work": ({"controller": _open_loop(signal="multisine", amplitude_v=1, base_hz=0.001,
                                                    frequencies_hz=[0.001 * k for k in range(1, 40)]),
                           "duration_s": 1200},
                          "controller.open_loop.frequencies_hz", "sine evaluations"),
    "ol_step_at_1e9": ({"controller": _open_loop(signal="step", amplitude_v=1, start_s=1e9)},
                       "controller.open_loop.start_s", "never start"),
    "ol_stop_after_end": ({"controller": _open_loop(signal="step", amplitude_v=1, stop_s=20)},
                          "controller.open_loop.stop_s", "after the run's end"),
    "ol_beyond_u_max": ({"controller": _open_loop(signal="sine", amplitude_v=3.6, frequency_hz=1)},
                        "controller.open_loop.amplitude_v", "beyond u_max_v"),
    # reach and range for every kind; watchdogs and mismatches within the run and the model
    "random_beyond_range": ({"reference": {"kind": "random", "peak_mm": 0.8}, "lab": {"laser_range_m": 0.0005}},
                            "reference", "laser's range"),
    "random_rms_beyond_range": ({"reference": {"kind": "random", "rms_mm": 0.2}, "lab": {"laser_range_m": 0.0005}},
                                "reference", "laser's range"),
    "random_unreachable": ({"reference": {"kind": "random", "peak_mm": 5}}, "reference", "beyond u_max_v"),
    "ramp_longer_than_run": ({"watchdog": {"ramp_s": 9.9}, "duration_s": 1, "reference": {"kind": "constant"}},
                             "watchdog.ramp_s", "longer than the run"),
    "end_ramp_longer_than_run": ({"watchdog": {"end_ramp_s": 2}, "duration_s": 1,
                                  "reference": {"kind": "constant"}}, "watchdog.end_ramp_s", "longer than the run"),
    "sim_mismatch_1e300": ({"sim": {"mismatch": {"gain": 1e300}}}, "sim.mismatch.gain", "<= 10"),
    "uncertainty_1e300": ({"controller": {**STRUCTURED, "uncertainty": {"freq": [0.9, 1e300]}}},
                          "controller.uncertainty.freq[1]", "<= 10"),
    "structured_gain_1e300": ({"controller": {**STRUCTURED, KIND: {**STRUCTURED[KIND], "k_v_per_m": 1e300}}},
                              f"controller.{KIND}", "unstable"),
    # what run refused and check let through
    "observer_model_noise_tiny": ({"feedback": "ieap", "estimator": {"kind": "observer",
                                                                     "model_noise_v_per_sqrt_hz": 1e-12}},
                                  "estimator", ""),
    "artifact_missing": ({"controller": {"type": "pi", "path": "missing.npz"}}, "controller.path", "missing.npz"),
    # keys that have no effect where they are written
    "reference_with_open_loop": ({"controller": _open_loop(signal="step", amplitude_v=1),
                                  "reference": {"kind": "sine", "frequency_hz": 1}}, "reference", "follows no reference"),
    "inverse_key_with_observer": ({"estimator": {"kind": "observer", "leak_hz": 0.1}}, "estimator.leak_hz",
                                  "only the inverse"),
    "observer_key_with_inverse": ({"estimator": {"sensor_noise_a": 1e-12}}, "estimator.sensor_noise_a",
                                  "only the observer"),
    "pi_section_with_structured": ({"controller": {**STRUCTURED, "pi": {"gm_min_db": 8}}}, "controller.pi",
                                   f"but type is '{KIND}'"),
    "hinf_section_with_open_loop": ({"controller": {**_open_loop(signal="zero"), "hinf": {"order": 4}}},
                                    "controller.hinf", "but type is 'open_loop'"),
    "discretization_with_open_loop": ({"controller": {**_open_loop(signal="zero"), "discretization": "zoh"}},
                                      "controller.discretization", "not designed"),
    "sweep_with_closed_loop": ({"sweep": {"f_min_hz": 1}}, "sweep", "identify sweep"),
    "stop_s_with_multisine": ({"controller": _open_loop(signal="multisine", amplitude_v=1, frequencies_hz=[1, 2],
                                                        stop_s=3)}, "controller.open_loop.stop_s", "not used by"),
    "frequency_with_step": ({"controller": _open_loop(signal="step", amplitude_v=1, frequency_hz=2)},
                            "controller.open_loop.frequency_hz", "not used by"),
    # ... also where the key is written at its default value (it has no effect either way)
    "start_s_at_default_with_constant": ({"reference": {"kind": "constant", "start_s": 0.5}}, "reference.start_s",
                                         "not used by"),
    "amplitude_at_default_with_zero": ({"controller": _open_loop(signal="zero", amplitude_v=2.0)},
                                       "controller.open_loop.amplitude_v", "not used by"),
    "leak_at_default_with_observer": ({"estimator": {"kind": "observer", "leak_hz": 0.02}}, "estimator.leak_hz",
                                      "only the inverse"),
    "observer_key_at_default_with_ieap_inverse": ({"feedback": "ieap", "estimator": {"kind": "inverse",
                                                                                     "sensor_noise_a": 5e-14}},
                                                  "estimator.sensor_noise_a", "only the observer"),
    # the record, the feedforward, the estimator, the sim, the rig file: a key of an effect that is off
    "out_dir_without_record": ({"record": {"enabled": False, "out_dir": "elsewhere"}}, "record.out_dir",
                               "record.enabled is false"),
    "flush_without_record": ({"record": {"enabled": False, "flush_s": 0.1}}, "record.flush_s",
                             "record.enabled is false"),
    "ff_key_without_ff": ({"feedforward": {"enabled": False, "peak_fraction": 0.7}},
                          "feedforward.peak_fraction", "feedforward.enabled is false"),
    "ff_default_key_without_ff": ({"feedforward": {"enabled": False, "order": 4}}, "feedforward.order",
                                  "feedforward.enabled is false"),
    "learning_gain_without_learning": ({"feedforward": {"learning_gain": 0.3}}, "feedforward.learning_gain",
                                       "learning is false"),
    "transition_delay_with_sine": ({"reference": {"kind": "sine", "frequency_hz": 1},
                                    "feedforward": {"transition_delay_s": 0.1}}, "feedforward.transition_delay_s",
                                   "not a sine reference"),
    "relax_tau_without_fraction": ({"feedback": "ieap", "estimator": {"back_relaxation_tau_s": 5}},
                                   "estimator.back_relaxation_tau_s", "back_relaxation_fraction is 0"),
    "sim_seed_without_draw": ({"sim": {"mismatch": {"gain": 1.1, "seed": 3}}}, "sim.mismatch.seed",
                              "only a draw"),
    "sim_relax_tau_without_effect": ({"sim": {"profile": "instruments", "back_relaxation_tau_s": 5}},
                                     "sim.back_relaxation_tau_s", "has no such effect"),
    "sim_mode_hz_with_residue_0": ({"sim": {"profile": "rig", "bending_mode_residue": 0, "bending_mode_hz": 80}},
                                   "sim.bending_mode_hz", "bending_mode_residue is 0"),
    "v_mon_scale_not_wired": ({"lab": {"ai_v_mon": None}}, "lab.voltage_monitor_v_per_v", "not wired"),
    "learn_from_laser_with_laser_feedback": ({"reference": {"kind": "sine", "frequency_hz": 1}, "duration_s": 5,
                                              "feedforward": {"learning": True, "learn_from": "laser"}},
                                             "feedforward.learn_from", "feeds the laser back already"),
    # huge or tiny numbers the schema let through, found where they overflowed or put nan into the sim's code
    "spin_1e308": ({"realtime": {"spin_us": 1e308}}, "realtime.spin_us", "<= 1e+06"),
    "laser_scale_tiny": ({"lab": {"laser_v_per_m": 1e-300}}, "lab.laser_v_per_m", "less than one ADC step"),
    "amplifier_offset_huge": ({"lab": {"amplifier_offset_v": 1e308}}, "lab.amplifier_offset_v", "amplifier's limit"),
    "sim_capacitance_tiny": ({"sim": {"actuator_capacitance_f": 1e-300}}, "sim.actuator_capacitance_f", ">= 1e-09"),
    "sim_rest_position_huge": ({"sim": {"initial_position_m": 1e308}}, "sim.initial_position_m", "<= 1"),
    "sim_laser_noise_huge": ({"sim": {"laser_noise_m": 1e308}}, "sim.laser_noise_m", "<= 0.01"),
    "sim_bending_mode_huge": ({"sim": {"profile": "rig", "bending_mode_hz": 1e308}}, "sim.bending_mode_hz", "<= 100000"),
    "sim_relax_tau_tiny": ({"sim": {"profile": "rig", "back_relaxation_tau_s": 1e-300}}, "sim.back_relaxation_tau_s",
                           ">= 0.001"),
    "sim_knee_tiny": ({"sim": {"gain_knee_v": 1e-320}}, "sim.gain_knee_v", "at least 1 mV"),
}


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_check_and_run_refuse_alike_in_one_line(name, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sections, key, cause = CORPUS[name]
    path = _config(tmp_path, name, **sections)
    checked = _refused(capsys, ["check", path], path, key, cause)
    assert not (tmp_path / "runs").exists(), "check writes nothing"
    ran = _refused(capsys, ["run", path, "--sim", "--seed", "1"], path, key, cause)
    assert checked == ran
    assert not list(tmp_path.glob("runs/*.h5")), "run started nothing"  # (its design cache it may keep)


def test_the_table_bound_is_what_the_refusal_says():
    """The bound the messages quote: a 30 min random signal at 10 kHz fits, one sample more does not."""
    from ieap_rt.config import FieldError
    from ieap_rt.references import ReferenceConfig, check_in_run

    ok = ReferenceConfig(kind="random", peak_mm=0.5, band_hz=(0.1, 2.0))
    check_in_run(ok, 10_000.0, MAX_TABLE_SAMPLES / 10_000.0)
    with pytest.raises(FieldError, match="table"):
        check_in_run(ok, 10_000.0, (MAX_TABLE_SAMPLES + 1) / 10_000.0)


@pytest.mark.parametrize("duration, key, cause", [
    ("1e15", "duration_s", "more than"),
    ("0.5", "reference.start_s", "never start"),  # the file's step at 0.5 s
    ("1e-6", "duration_s", "at least one sample"),
])
def test_a_duration_override_is_validated_as_the_file_is(duration, key, cause, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = _config(tmp_path, reference={"kind": "step", "start_s": 0.5})
    _refused(capsys, ["run", path, "--sim", "--duration", duration], path, key, cause, f"--duration {float(duration):g}")
    assert not (tmp_path / "runs").exists()


def test_a_duration_shorter_than_the_sine_period_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = _config(tmp_path, reference={"kind": "sine", "frequency_hz": 0.5, "start_s": 0})
    _refused(capsys, ["run", path, "--sim", "--duration", "1.5"], "reference.frequency_hz", "(with --duration 1.5)")


def test_a_sweep_too_slow_to_play_is_refused_before_it_starts(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for f_min in (1e-6, 1e-4):
        path = _config(tmp_path, controller={"type": "open_loop"}, sweep={"f_min_hz": f_min, "f_max_hz": 10})
        _refused(capsys, ["check", path], path, "sweep:", "controller.open_loop.frequency_hz", "table")
        _refused(capsys, ["identify", "sweep", path, "--sim"], path, "sweep:", "table")
    assert not (tmp_path / "runs").exists()


def test_the_shipped_configs_still_pass(capsys):
    """The key checks refuse no shipped config (their sections are all used)."""
    root = REPO / "configs"
    for p in sorted(root.glob("*.yaml")):
        from ieap_rt.experiment_config import load_experiment

        load_experiment(p)


def test_a_run_file_option_without_a_run_file_is_refused(tmp_path, capsys, monkeypatch):
    """--out where no run file is written has no effect; --no-record on a config with an out_dir is fine."""
    monkeypatch.chdir(tmp_path)
    off = _config(tmp_path, "off", record={"enabled": False}, duration_s=0.2, reference={"kind": "constant"})
    _refused(capsys, ["run", off, "--sim", "--out", "x"], off, "record.enabled is false", "--out has no effect")
    on = _config(tmp_path, "on", record={"out_dir": "kept"}, duration_s=0.2, reference={"kind": "constant"})
    _refused(capsys, ["run", on, "--sim", "--no-record", "--out", "x"], "--out with --no-record")
    assert not (tmp_path / "x").exists() and not (tmp_path / "kept").exists()
    assert _exit(["run", on, "--sim", "--seed", "1", "--no-record"]) == 0
    assert not (tmp_path / "kept").exists()


@pytest.mark.parametrize("sweep, key", [
    ({"min_duration_s": 1e308}, "sweep.min_duration_s"),  # (was an OverflowError: exit 3)
    ({"settle_periods": 1e308}, "sweep.settle_periods"),
    ({"frequencies_hz": [1, 2, 3], "f_min_hz": 0.5}, "sweep.f_min_hz"),
    ({"frequencies_hz": [1, 2, 3], "n_frequencies": 16}, "sweep.n_frequencies"),  # at its default: still no effect
    ({"signal": "sine", "multisine_base_hz": 0.5}, "sweep.multisine_base_hz"),
])
def test_a_sweep_key_without_effect_is_refused(sweep, key, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = _config(tmp_path, controller={"type": "open_loop"}, sweep=sweep)
    cause = "<= 1e+09" if key in ("sweep.min_duration_s", "sweep.settle_periods") else "no effect" if "f_" in key or "n_" in key else "only a"
    checked = _refused(capsys, ["check", path], path, key, cause)
    swept = _refused(capsys, ["identify", "sweep", path, "--sim"], path, key)
    assert checked == swept
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("table", ["text", "fifo", "/dev/zero"])
def test_check_reads_the_initial_table_as_run_does(table, tmp_path, capsys, monkeypatch):
    """The learner's initial table is read by check too: a file run refuses, check refuses alike (a FIFO
    is not waited on)."""
    import os

    monkeypatch.chdir(tmp_path)
    if table == "text":
        (tmp_path / "t.h5").write_text("not a run file")
    elif table == "fifo":
        os.mkfifo(tmp_path / "t.h5")
    path = _config(tmp_path, reference={"kind": "sine", "frequency_hz": 1}, duration_s=3,
                   feedforward={"initial_table": table if table.startswith("/") else "t.h5"})
    checked = _refused(capsys, ["check", path], path, "feedforward.initial_table")
    ran = _refused(capsys, ["run", path, "--sim", "--seed", "1"], path, "feedforward.initial_table")
    assert checked == ran


def test_a_saturation_window_longer_than_the_run_is_held_to_a_finite_count():
    """watchdog.saturation_window_s beyond the run (1e308 s) never trips, as any window longer than the
    run, and its sample count stays an integer (was an OverflowError)."""
    import dataclasses

    from ieap_rt.experiment_config import load_experiment
    from ieap_rt.rt.setup import prepare

    exp = load_experiment(REPO / "configs" / "pi_ipmc2.yaml")
    exp = exp.replace(duration_s=0.5, watchdog=dataclasses.replace(exp.cfg.watchdog, saturation_window_s=1e308))
    prep = prepare(exp, sim=True, pacing="free", seed=0, preflight=False, save_controller=False)
    assert prep.plan.sat_window == prep.plan.n_samples + 1

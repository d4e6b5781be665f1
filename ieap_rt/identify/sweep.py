"""``ieap-rt identify sweep CONFIG``: frequency responses measured with open-loop voltages.

The paper's procedure (section 2.5): sine voltages of 2 V at log-spaced frequencies in 0.2-15 Hz, each
for at least two periods and at least 30 s, applied one after the other; the tip position (laser) and
the sensor's short-circuit current are recorded, magnitude and phase extracted. Here every frequency
is one open-loop run (``controller: {type: open_loop}``) through the same loop, backend, watchdogs
and run file as ``ieap-rt run``, started with :func:`ieap_rt.runner.run_config`; the responses come
from the run files (:mod:`.frf`) and go into one sweep file (:mod:`.sweepfile`). Instead of the
sines, one multisine run can excite every frequency at once (``signal: multisine``).

The experiment config's ``sweep`` section (all optional)::

    sweep:
      signal: sine             # sine (one run per frequency) | multisine (one run)
      f_min_hz: 0.2
      f_max_hz: 15.0
      n_frequencies: 16        # log-spaced; or give frequencies_hz: [...]
      amplitude_v: 2.0         # sine amplitude; the multisine's peak
      amplitudes_v: null       # sine: [A1, A2, ...]: every frequency at each of these amplitudes (an
                               #   amplitude sweep: the input curve, identify fit --curve; .curve)
      min_periods: 2           # measured at least this many periods ...
      min_duration_s: 30       # ... and at least this long, after
      settle_s: 5.0            # the settling discarded at the start of each run (at least
      settle_periods: 1        #   this many periods), rounded up to whole periods
      max_blocks: 10           # the measurement is split into this many blocks for the scatter
      multisine_base_hz: null  # multisine: the base frequency (default: f_min_hz)

A run that does not complete (a watchdog, a stop) or a voltage that reached the limit makes the
sweep fail with one line (exit 2); the runs made so far stay in ``DIR/runs``. The settling default
(5 s) covers the slowest shipped actuator pole (cpc1's 0.91 rad/s: 1 % after 5 s) and the resonance's
decay (ipmc2: xi wn = 5.5 /s).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Literal

import numpy as np

from ..config import FieldError, param, parse, written
from ..design.controllers.openloop import OpenLoopConfig, multisine_tones, played_frequency
from ..errors import ConfigError, IdentifyError, RunAborted, UsageError
from ..experiment_config import Experiment, ExperimentConfig, load_experiment
from .frf import block_responses, summarize, unwrap_deg
from .materialfile import write_new
from .sweepfile import SweepFile, SweepPoint, dump_sweep

__all__ = ["SweepConfig", "SweepRun", "plan_sweep", "analyse_run", "run_sweep", "sweep_command", "zoh_factor"]


@dataclass(frozen=True, kw_only=True)
class SweepConfig:
    """The ``sweep`` section of an experiment config (see the module docstring)."""

    signal: Literal["sine", "multisine"] = param("sine")
    f_min_hz: float = param(0.2, gt=0, unit="Hz")
    f_max_hz: float = param(15.0, gt=0, unit="Hz")
    n_frequencies: int = param(16, ge=3, le=200)
    frequencies_hz: tuple[float, ...] | None = param(None, gt=0, unit="Hz", doc="explicit list (overrides the range)")
    amplitude_v: float = param(2.0, gt=0, unit="V")
    amplitudes_v: tuple[float, ...] | None = param(
        None, gt=0, unit="V", doc="sine: every frequency at each of these amplitudes (an amplitude sweep)")
    min_periods: float = param(2.0, ge=2, le=1e9, doc="measured periods at least")
    min_duration_s: float = param(30.0, ge=0, le=1e9, unit="s", doc="measured time at least")
    settle_s: float = param(5.0, ge=0, le=1e9, unit="s", doc="discarded at the start of each run")
    settle_periods: float = param(1.0, ge=0, le=1e9, doc="discarded periods at least")
    max_blocks: int = param(10, ge=2, le=1000)
    multisine_base_hz: float | None = param(None, gt=0, unit="Hz")

    def validate(self) -> None:
        if self.frequencies_hz is not None:  # the list replaces the range
            for name in ("f_min_hz", "f_max_hz", "n_frequencies"):
                if written(self, name):
                    raise FieldError(name, "frequencies_hz is given and replaces the range: it has no effect (remove "
                                           "one of them)")
        if self.signal == "sine" and written(self, "multisine_base_hz"):
            raise FieldError("multisine_base_hz", "signal is 'sine': only a multisine has a base frequency (remove it)")
        if self.frequencies_hz is None and self.f_min_hz >= self.f_max_hz:
            raise FieldError("f_max_hz", f"must be above f_min_hz ({self.f_min_hz:g} Hz)")
        if self.frequencies_hz is not None:
            f = self.frequencies_hz
            if len(f) < (1 if self.amplitudes_v is not None else 3):  # an amplitude sweep: one is enough
                raise FieldError("frequencies_hz", f"need at least 3 frequencies, got {len(f)}")
            if any(b <= a for a, b in zip(f, f[1:])):
                raise FieldError("frequencies_hz", "must increase")
        if self.amplitudes_v is not None:
            a = self.amplitudes_v
            if self.signal != "sine":
                raise FieldError("amplitudes_v", "an amplitude sweep plays sines (signal: sine)")
            if len(a) < 3:
                raise FieldError("amplitudes_v", f"need at least 3 amplitudes, got {len(a)}")
            if any(y <= x for x, y in zip(a, a[1:])):
                raise FieldError("amplitudes_v", "must increase")

    def amplitudes(self) -> tuple[float, ...]:
        """The played amplitudes (one, or those of an amplitude sweep)."""
        return self.amplitudes_v if self.amplitudes_v is not None else (self.amplitude_v,)

    def freqs(self) -> np.ndarray:
        if self.frequencies_hz is not None:
            return np.asarray(self.frequencies_hz, float)
        return np.logspace(math.log10(self.f_min_hz), math.log10(self.f_max_hz), self.n_frequencies)


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: what it plays and how long."""

    index: int
    open_loop: OpenLoopConfig
    freqs_hz: tuple[float, ...]  #: played frequencies
    period_samples: int
    settle_s: float
    duration_s: float


def _whole(t_s: float, period_s: float) -> float:
    return math.ceil(t_s / period_s - 1e-9) * period_s


def plan_sweep(sc: SweepConfig, rate_hz: float) -> list[SweepRun]:
    """The runs of a sweep (setup; no I/O)."""
    runs: list[SweepRun] = []
    if sc.signal == "sine":
        played = sorted({played_frequency(f, rate_hz) for f in sc.freqs()})
        for f in played:
            n = int(round(rate_hz / f))
            T = n / rate_hz
            settle = _whole(max(sc.settle_s, sc.settle_periods * T), T)
            meas = _whole(max(sc.min_periods * T, sc.min_duration_s), T)
            for amp in sc.amplitudes():
                ol = OpenLoopConfig(signal="sine", amplitude_v=amp, frequency_hz=f)
                runs.append(SweepRun(len(runs), ol, (f,), n, settle, settle + meas))
        return runs
    base = sc.multisine_base_hz or float(sc.freqs()[0])
    n0 = max(2, int(round(rate_hz / base)))
    base = rate_hz / n0
    harmonics = sorted({max(1, int(round(f / base))) for f in sc.freqs()})
    tones = tuple(h * base for h in harmonics)
    n, _, tone_hz = multisine_tones(tones, base, rate_hz)
    T = n / rate_hz
    settle = _whole(max(sc.settle_s, sc.settle_periods * T), T)
    meas = _whole(max(sc.min_periods * T, sc.min_duration_s), T)
    ol = OpenLoopConfig(signal="multisine", amplitude_v=sc.amplitude_v, frequencies_hz=tones, base_hz=base)
    return [SweepRun(0, ol, tuple(float(f) for f in tone_hz), n, settle, settle + meas)]


def zoh_factor(freqs_hz: np.ndarray, rate_hz: float) -> np.ndarray:
    """The DAC's zero-order hold: the applied staircase's fundamental is the samples' times
    e^(-j w T/2) sinc(w T / 2) (T = 1/rate); the voltage amplitude is corrected by it."""
    wT = 2.0 * math.pi * np.asarray(freqs_hz, float) / rate_hz
    return np.exp(-0.5j * wT) * np.sinc(wT / (2.0 * math.pi))


#: an amplitude sweep's fits take the harmonics up to this one too (a nonlinear plant's: :mod:`.frf`)
AMPLITUDE_SWEEP_HARMONICS = 9


def analyse_run(path: Path, run: SweepRun, rate_hz: float, max_blocks: int, harmonics: int = 1) -> list[SweepPoint]:
    """The sweep points of one run file (raises IdentifyError for a run that did not complete or
    whose voltage reached the limit); ``harmonics``: :func:`~.frf.block_responses`'."""
    from ..datalog.reader import open_run
    from ..shm.ring import FLAG_ENDING, FLAG_SATURATED, FLAG_STOPPING, FLAG_WATCHDOG

    with open_run(path) as r:
        reason = r.end_reason
        if reason != "completed":
            raise IdentifyError(
                f"sweep: {', '.join(f'{f:.4g}' for f in run.freqs_hz)} Hz: the run stopped ({reason or 'unfinished'}); "
                f"run file {path}"
            )
        u = r.array("u_v")
        x = r.array("laser_m")
        i = r.array("sensor_a")
        flags = r.array("flags").astype(np.int64)
    # the run's own end (the ramp to 0 V that closes a completed run) is not part of the measurement
    ending = np.flatnonzero(flags & (FLAG_ENDING | FLAG_WATCHDOG | FLAG_STOPPING))
    if ending.size:
        k_end = int(ending[0])
        u, x, i, flags = u[:k_end], x[:k_end], i[:k_end], flags[:k_end]
    sat = int(np.count_nonzero(flags & FLAG_SATURATED))
    if sat:
        raise IdentifyError(
            f"sweep: {run.freqs_hz[0]:.4g} Hz: the voltage was at the limit in {sat} samples: lower sweep.amplitude_v; "
            f"run file {path}"
        )
    f = np.asarray(run.freqs_hz)
    where = f"sweep: run file {path}"
    br = block_responses(u, {"x": x, "i": i}, rate_hz=rate_hz, period_samples=run.period_samples, freqs_hz=f,
                         settle_s=run.settle_s, max_blocks=max_blocks, where=where, harmonics=harmonics)
    z = zoh_factor(f, rate_hz)
    pos = summarize(br.ratios["x"] / z)
    cur = summarize(br.ratios["i"] / z)
    sen = summarize(br.ratios["i"] / br.ratios["x"])
    amps = np.abs(np.mean(br.drive, axis=0))
    out = []
    for k in range(f.size):
        p, c, s = pos[k], cur[k], sen[k]
        out.append(SweepPoint(
            frequency_hz=float(f[k]), amplitude_v=float(amps[k]),
            position_mag_m_v=abs(p.value), position_phase_deg=math.degrees(np.angle(p.value)),
            position_mag_std_db=p.mag_std_db, position_phase_std_deg=p.phase_std_deg,
            current_mag_a_v=abs(c.value), current_phase_deg=math.degrees(np.angle(c.value)),
            current_mag_std_db=c.mag_std_db, current_phase_std_deg=c.phase_std_deg,
            sensing_mag_a_m=abs(s.value), sensing_phase_deg=math.degrees(np.angle(s.value)),
            sensing_mag_std_db=s.mag_std_db, sensing_phase_std_deg=s.phase_std_deg,
            n_blocks=p.n_blocks, run_file=str(path),
        ))
    return out


def _continuous(points: list[SweepPoint]) -> list[SweepPoint]:
    """Phases made continuous along frequency (the first point's in (-180, 180])."""
    phases = {f"{ch}_phase_deg": unwrap_deg(np.array([getattr(p, f"{ch}_phase_deg") for p in points]))
              for ch in ("position", "current", "sensing")}
    return [dataclasses.replace(p, position_phase_deg=float(phases["position_phase_deg"][i]),
                                current_phase_deg=float(phases["current_phase_deg"][i]),
                                sensing_phase_deg=float(phases["sensing_phase_deg"][i]))
            for i, p in enumerate(points)]


class _Progress:
    """A one-line progress bar on a terminal; one line per step elsewhere."""

    def __init__(self, total_s: float, n: int, stream=None) -> None:
        self.total_s, self.n = total_s, n
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self.t0 = time.monotonic()

    def update(self, done: int, done_s: float, text: str) -> None:
        frac = done_s / self.total_s if self.total_s else 1.0
        bar = "#" * int(round(30 * frac))
        el = time.monotonic() - self.t0
        eta = el / frac - el if frac > 0 else float("nan")
        line = f"[{bar:30s}] {done}/{self.n} runs, {done_s:.0f}/{self.total_s:.0f} s measured | {text} | ETA {eta:.0f} s"
        if self.tty:
            self.stream.write("\r" + line + " " * 4)
            if done == self.n:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def sweep_config(cfg: ExperimentConfig) -> SweepConfig:
    """The parsed ``sweep`` section; checks it against the experiment (one-line ConfigError)."""
    from ..design.controllers.openloop import KIND as OPEN_LOOP

    src = cfg.source or "<config>"
    if cfg.controller.kind is not OPEN_LOOP:  # the sweep replaces that kind's section run by run
        raise ConfigError(f"{src}: controller.type: a sweep runs open loop: set controller: {{type: {OPEN_LOOP.name}}}, "
                          f"got {cfg.controller.type!r}")
    if not cfg.record.enabled:
        raise ConfigError(f"{src}: record.enabled: a sweep needs its run files (set it true)")
    sc = parse(SweepConfig, cfg.sweep, source=src, path="sweep")
    for key, amp in (("amplitude_v", sc.amplitude_v), ("amplitudes_v", max(sc.amplitudes()))):
        if amp > cfg.u_max_v:
            raise ConfigError(f"{src}: sweep.{key}: {amp:g} V is beyond u_max_v ({cfg.u_max_v:g} V)")
    nyq = 0.5 * cfg.rate_hz
    top = float(sc.freqs()[-1])
    if top >= 0.25 * nyq:
        raise ConfigError(f"{src}: sweep: {top:g} Hz is too close to the loop's Nyquist frequency ({nyq:g} Hz)")
    for run in plan_sweep(sc, cfg.rate_hz):  # each run as it will be started, validated as a config file is
        try:
            sweep_run_config(cfg, sc, run)
        except ConfigError as exc:
            what = f"{run.freqs_hz[0]:.4g} Hz" if sc.signal == "sine" else "the multisine"
            msg = str(exc).removeprefix(f"{src}: ")
            raise ConfigError(f"{src}: sweep: {what}: {msg}") from None
    return sc


def run_name(cfg: ExperimentConfig, sc: SweepConfig, run: SweepRun) -> str:
    """The config name (and so the run file's name) of one run of the sweep."""
    if sc.signal != "sine":
        return f"{cfg.name}_multisine"
    amp = "" if sc.amplitudes_v is None else f"_{run.open_loop.amplitude_v:.4g}V"
    return f"{cfg.name}_sweep{run.index:02d}_{run.freqs_hz[0]:.4g}Hz{amp}"


def sweep_run_config(cfg: ExperimentConfig, sc: SweepConfig, run: SweepRun) -> ExperimentConfig:
    """The experiment config of one run of the sweep (validated: ConfigError)."""
    ctrl = dataclasses.replace(cfg.controller, section=run.open_loop)
    # the closing ramp to 0 V comes on top of the measured whole periods
    ramp_s = cfg.watchdog.end_ramp_s if cfg.watchdog.end_ramp_s is not None else cfg.watchdog.ramp_s
    return cfg.with_changes(name=run_name(cfg, sc, run), duration_s=run.duration_s + ramp_s + 2.0 / cfg.rate_hz,
                            controller=ctrl)


def run_sweep(exp: Experiment, *, sim: bool, out_dir: Path, seed: int | None, progress: bool = True,
              realtime: bool | None = None, control=None) -> tuple[SweepFile, list[Path]]:
    """Run the sweep of the resolved open-loop experiment ``exp`` and return its measured responses
    (and the run files).

    ``control``: the sweep's registration (:class:`ieap_rt.view.control.Control`): a stop through it
    stops the running run (``stopped:remote``) and so the sweep (one line)."""
    from ..runner import run_config

    cfg = exp.cfg
    sc = sweep_config(cfg)
    runs = plan_sweep(sc, cfg.rate_hz)
    total = sum(r.duration_s for r in runs)
    bar = _Progress(total, len(runs)) if progress else None
    runs_dir = out_dir / "runs"
    points: list[SweepPoint] = []
    paths: list[Path] = []
    done_s = 0.0
    backend = ""
    base_seed = seed
    for run in runs:
        f0 = run.freqs_hz[0]
        if control is not None and control.poll():
            raise IdentifyError(f"sweep: stopped (stopped:remote) before {f0:.4g} Hz; the runs made so far are in "
                                f"{runs_dir}")
        # the run's signal, name and length; its material is the sweep's (resolved once)
        exp_r = Experiment(sweep_run_config(cfg, sc, run), exp.material)
        res = run_config(exp_r, sim=sim, out_dir=runs_dir,
                         seed=None if base_seed is None else base_seed + run.index, realtime=realtime, control=control)
        if base_seed is None:
            base_seed = None if res.seed is None else int(res.seed) - run.index
        if res.reason.startswith("interrupted"):  # a signal: the run stopped at 0 V; so does the sweep
            raise RunAborted(res.reason, f"sweep: {f0:.4g} Hz: the run was {res.reason} (at 0 V; run file "
                                         f"{res.path}); no sweep file was written")
        if res.path is None:
            raise IdentifyError(f"sweep: {f0:.4g} Hz: no run file was written ({res.reason})")
        pts = analyse_run(res.path, run, cfg.rate_hz, sc.max_blocks,
                          1 if sc.amplitudes_v is None else AMPLITUDE_SWEEP_HARMONICS)
        if not backend:
            from ..datalog.reader import open_run

            with open_run(res.path) as rr:
                backend = str(rr.meta.get("backend", ""))
        points += pts
        paths.append(res.path)
        done_s += run.duration_s
        if bar:
            p = pts[-1]
            bar.update(run.index + 1, done_s, f"{p.frequency_hz:6.3g} Hz |G| {p.position_mag_m_v * 1e3:.3g} mm/V "
                       f"{p.position_phase_deg:6.1f} deg")
    points.sort(key=lambda p: (p.frequency_hz, p.amplitude_v))
    material = cfg.material
    if "/" in material or material.endswith((".yaml", ".yml")):
        material = str(Path(material).resolve())
    sw = SweepFile(
        kind="ieap-rt-sweep", config=str(cfg.source), material=material, backend=backend, signal=sc.signal,
        amplitude_v=max(sc.amplitudes()), amplitudes_v=sc.amplitudes_v,
        created_utc=datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        seed=base_seed, points=tuple(_continuous(points)),
    )
    return sw, paths


def sweep_path(cfg: ExperimentConfig, out_dir: Path) -> Path:
    """Where the sweep file goes: ``DIR/<config name>_sweep.yaml``."""
    return out_dir / f"{cfg.name}_sweep.yaml"


def sweep_command(config: str, *, sim: bool, out_dir: str | None, seed: int | None, force: bool, view=None) -> int:
    """The ``identify sweep`` sub-command; returns 0 (errors are exceptions: one line, exit 2).

    ``view``: serve the sweep's live page (docs/view.md)."""
    if out_dir is not None and (not out_dir.strip() or "\0" in out_dir):
        raise UsageError(f"--out: {out_dir!r} is not a usable path; give the directory of the sweep file")
    from ..view.attach import check_view_options, start_view_of_runs
    from ..view.campaign import Planned
    from ..view.control import Control

    if view is not None:
        check_view_options(view)
    exp = load_experiment(config)
    cfg = exp.cfg
    sc = sweep_config(cfg)
    out = Path(out_dir) if out_dir is not None else Path(cfg.record.out_dir) / "sweeps"
    target = sweep_path(cfg, out)
    if target.exists() and not force:
        raise ConfigError(f"{target}: exists; not overwritten (use --force)")
    runs = plan_sweep(sc, cfg.rate_hz)
    total = sum(r.duration_s for r in runs)
    print(f"ieap-rt identify sweep {cfg.name}: {len(runs)} open-loop {sc.signal} run(s), {'/'.join(f'{a:g}' for a in sc.amplitudes())} V, "
          f"{runs[0].freqs_hz[0]:.3g}-{runs[-1].freqs_hz[-1]:.3g} Hz, {total:.0f} s in all, backend "
          f"{'sim' if sim else cfg.backend.driver}")
    control = Control.open("sweep", out_dir=out, config=cfg.name)
    t0 = time.time()
    plan = [Planned(run_name(cfg, sc, r), out / "runs", f"*_{run_name(cfg, sc, r)}.h5", since=t0 - 1.0) for r in runs]
    page = None if view is None else start_view_of_runs(view, "sweep", cfg.name, plan, control)
    try:
        sw, paths = run_sweep(exp, sim=sim, out_dir=out, seed=seed, control=control)
    finally:
        if page is not None:
            page.close()
        if control is not None:
            control.close()
    write_new(target, dump_sweep(sw), force=force, what="sweep file")
    print(f"wrote {target} ({len(sw.points)} frequencies; {len(paths)} run files in {out / 'runs'}; {sw.backend})")
    return 0

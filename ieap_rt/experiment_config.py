"""The experiment config: what ``ieap-rt run``, ``design`` and ``check`` read.

::

    name: hinf_ipmc2          # optional; default: the file's stem
    material: ipmc2           # a shipped material, or a path (relative to this file)
    feedback: laser           # laser | ieap
    rate_hz: 10000
    u_max_v: 3.5              # actuator voltage limit (paper: 3.5 V)
    duration_s: 15
    controller: {type: hinf}                     # see ieap_rt.design.config
    estimator: {}                                # IEAP feedback: the observer (kind: inverse: the paper's)
    reference: {kind: step, amplitude_mm: 1}     # see ieap_rt.references
    feedforward: {}                              # u_ff from the model and the reference (on by default)
    backend: {driver: nidaq, options: {}}        # the rig; `--sim` picks the `sim` driver
    sim: {}                                      # options of the simulated plant (sim driver)
    rig: lab                                     # the rig file (configs/rig/lab.yaml), see ieap_rt.rig
    lab: {}                                      # single values of the rig file overridden here
    watchdog: {}
    realtime: {}
    record: {}
    sweep: {}                                    # ieap-rt identify sweep (ieap_rt.identify.sweep)

Values the paper or the data sheets leave uncertain are marked *unverified* in the rig file
(:class:`~ieap_rt.rig.LabConfig`, ``configs/rig/lab.yaml``).
"""

from __future__ import annotations

import copy
import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from .config import FieldError, param, parse, read_yaml, written
from .design.config import ControllerConfig
from .design.estimators import EstimatorConfig, default_estimator
from .design.feedforward import FeedforwardConfig
from .errors import ConfigError
from .references import ReferenceConfig, check_in_run
from .rig import LabConfig, load_lab
from .shm.ring import CHANNELS

if TYPE_CHECKING:
    from .materials import Material

__all__ = [
    "ExperimentConfig",
    "EstimatorConfig",
    "BackendConfig",
    "LabConfig",
    "WatchdogConfig",
    "RealtimeConfig",
    "RecordConfig",
    "Experiment",
    "load_experiment",
    "resolve_config",
    "resolve_material",
    "merge_overrides",
]


@dataclass(frozen=True, kw_only=True)
class BackendConfig:
    """Which backend plugin drives the rig, and its own options (validated by the plugin)."""

    driver: str = param("nidaq", doc="entry-point name in group ieap_rt.drivers")
    options: dict = param(default_factory=dict, doc="the driver's options")


@dataclass(frozen=True, kw_only=True)
class WatchdogConfig:
    """Conditions that stop the loop and ramp the actuator to 0 V."""

    saturation_window_s: float | None = param(
        None, gt=0, unit="s", doc="|u| at the limit this long trips; null: one reference period, else 1 s"
    )
    late_max: int = param(
        100, ge=1,
        doc="this many late samples in a row trip (paced runs). 100 = 10 ms at 10 kHz: a 10 ms gap costs "
            "~12 deg of the H-inf loops' ~68 deg phase margin at their ~3.4 Hz crossover, and rides out "
            "the few-ms stalls a shared (virtual) machine gives a non-real-time kernel",
    )
    ramp_s: float = param(0.01, ge=0, unit="s", doc="ramp time of the command to 0 V after a trip")
    end_ramp_s: float | None = param(
        None, ge=0, unit="s",
        doc="ramp of the command to 0 V that ends a completed run (the last samples of duration_s; the "
            "file's last row is 0 V); null: ramp_s; 0: one sample at 0 V",
    )
    laser_range: bool = param(True, doc="trip when the laser reads at or beyond its range")
    estimate_error_mm: float | None = param(
        None, gt=0, unit="mm",
        doc="IEAP feedback: trip when |estimate - laser| exceeds this (the laser must be present); null: off",
    )
    guardian_timeout_s: float = param(
        0.04, gt=0, le=1.0, unit="s",
        doc="the guardian (a process outside the run's group) stops the output when the loop has not beaten "
            "for this long and is dead, stopped or blocked; 40 ms + its 5 ms poll keeps the stop within 100 ms",
    )


@dataclass(frozen=True, kw_only=True)
class RealtimeConfig:
    """Pacing and OS real-time options (each warns and goes on where not permitted)."""

    spin_us: float = param(
        20.0, ge=0, le=1e6, unit="us",
        doc="sleep until this long before a deadline, then spin (with 1 us timer slack the sleep overshoots by "
            "~5-10 us here; spinning less leaves the CPU to others, and fewer samples late on a shared machine)",
    )
    priority: int | None = param(
        80, ge=1, le=99,
        doc="SCHED_FIFO priority of a paced run's loop (needs root, CAP_SYS_NICE or `ulimit -r`; where not "
            "permitted: a warning, normal scheduling); null: normal scheduling")
    cpu: int | Literal["auto"] | None = param(
        "auto", ge=0,
        doc="pin the loop process to this CPU, and the run's other processes (supervisor, writer, guardian, "
            "live page) to the other CPUs; auto: the last CPU, in a paced run on a machine of 2 or more CPUs; "
            "null: no pinning")
    mlockall: bool = param(False, doc="lock the loop's memory (needs CAP_IPC_LOCK or root)")


@dataclass(frozen=True, kw_only=True)
class RecordConfig:
    """The run file."""

    enabled: bool = param(True)
    out_dir: str = param("runs", doc="directory of run files (--out overrides)")
    flush_s: float = param(0.5, gt=0, le=0.5, unit="s", doc="flush to disk at least this often (<= 0.5 s keeps a kill's loss under 1 s)")
    ring_s: float = param(20.0, ge=1.0, unit="s", doc="ring buffer length between loop and writer")


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig:
    """One experiment: material, controller, feedback, reference, backend and the safety limits."""

    name: str = param("", doc="default: the config file's stem")
    material: str = param(doc="shipped material name or a path")
    feedback: Literal["laser", "ieap"] = param("laser")
    rate_hz: float = param(10_000.0, gt=0, le=100_000, unit="Hz")
    u_max_v: float = param(3.5, gt=0, le=20.0, unit="V", doc="actuator voltage limit")
    duration_s: float = param(15.0, gt=0, unit="s")
    controller: ControllerConfig = param(doc="see ieap_rt.design.config")
    estimator: EstimatorConfig = param(
        default_factory=EstimatorConfig, doc="the position estimator, by kind (ieap_rt.design.estimators)")
    reference: ReferenceConfig = param(default_factory=ReferenceConfig)
    feedforward: FeedforwardConfig = param(
        default_factory=FeedforwardConfig, doc="u_ff from the model and the reference (ieap_rt.design.feedforward)")
    backend: BackendConfig = param(default_factory=BackendConfig)
    sim: dict = param(default_factory=dict, doc="options of the simulated plant (sim driver)")
    rig: str = param("lab", doc="the rig file: a shipped name (configs/rig/NAME.yaml) or a path (relative to this file)")
    lab: LabConfig = param(default_factory=LabConfig, doc="the rig file's values; the config's lab: overrides single ones")
    watchdog: WatchdogConfig = param(default_factory=WatchdogConfig)
    realtime: RealtimeConfig = param(default_factory=RealtimeConfig)
    record: RecordConfig = param(default_factory=RecordConfig)
    sweep: dict = param(default_factory=dict, doc="options of ieap-rt identify sweep (ieap_rt.identify.sweep.SweepConfig)")
    source: str = param("", doc="set by the loader: the file this came from")

    def __post_init__(self) -> None:
        if self.estimator.kind is None:  # the feedback's default estimator, resolved once here
            object.__setattr__(self, "estimator", self.estimator.resolved(default_estimator(self.feedback)))

    @property
    def dt_s(self) -> float:
        """Loop period [s]."""
        return 1.0 / self.rate_hz

    def validate(self) -> None:
        if not self.record.out_dir.strip() or "\0" in self.record.out_dir:
            raise FieldError("record.out_dir", f"{self.record.out_dir!r} is not a usable path; give the directory "
                                               "of the run files")
        if self.duration_s * self.rate_hz < 1.0:
            raise FieldError("duration_s", f"must last at least one sample (1/rate_hz = {1 / self.rate_hz:g} s)")
        if self.duration_s * self.rate_hz > MAX_SAMPLES:
            raise FieldError("duration_s", f"{self.duration_s:g} s at {self.rate_hz:g} Hz is more than {MAX_SAMPLES:.3g} "
                                           "samples (a run file of petabytes); split it into shorter runs")
        ring_bytes = self.record.ring_s * self.rate_hz * RING_ROW_BYTES
        if ring_bytes > max_ring_bytes():
            raise FieldError("record.ring_s", f"{self.record.ring_s:g} s of samples is {ring_bytes / 2**30:.3g} GiB of "
                                              f"shared memory, more than this machine can give "
                                              f"({max_ring_bytes() / 2**30:.3g} GiB: a quarter of its memory)")
        if not self.controller.kind.closed_loop and self.feedforward != FeedforwardConfig():
            raise FieldError("feedforward", "an open-loop run applies its voltage signal as it is: it has no "
                                            "feedforward (remove the section)")
        _check_learning(self)
        self._check_signal()
        self._check_used()
        if self.watchdog.ramp_s * 2 > self.record.ring_s:
            raise FieldError("watchdog.ramp_s", "must be shorter than half of record.ring_s (the ramp is recorded)")
        try:  # the keys of the kind the feedback resolved (a null kind is checked only here)
            self.estimator.validate()
        except FieldError as exc:
            raise FieldError(f"estimator.{exc.key}", exc.message) from None
        if (self.watchdog.end_ramp_s or 0.0) * 2 > self.record.ring_s:
            raise FieldError("watchdog.end_ramp_s", "must be shorter than half of record.ring_s (the ramp is recorded)")
        for key in ("ramp_s", "end_ramp_s"):  # the end ramp is the run's last samples, ramp_s its default
            ramp = getattr(self.watchdog, key)
            if ramp is not None and ramp > self.duration_s:
                raise FieldError(f"watchdog.{key}", f"{ramp:g} s is longer than the run (duration_s {self.duration_s:g} s)")
        if self.u_max_v > self.lab.amplifier_limit_v:
            raise FieldError("u_max_v", f"must be <= lab.amplifier_limit_v ({self.lab.amplifier_limit_v:g} V)")
        if self.u_max_v > self.lab.dac_range_v * self.lab.amplifier_gain_v_per_v:
            raise FieldError("u_max_v", "is beyond what the DAC range times the amplifier gain can reach")

    def _check_signal(self) -> None:
        """What the loop plays fits the run: the reference (or the open-loop voltage) starts within
        it, shows a period in it, lies below Nyquist, and its table is within MAX_TABLE_SAMPLES."""
        fits = self.controller.kind.fits
        if fits is not None:  # a kind that plays its own signal (open loop) checks it: no reference is played
            try:
                fits(self)
            except FieldError as exc:
                raise FieldError(f"controller.{self.controller.type}.{exc.key}", exc.message) from None
            return
        try:
            check_in_run(self.reference, self.rate_hz, self.duration_s)
        except FieldError as exc:
            raise FieldError("reference." + exc.key, exc.message) from None

    def _check_used(self) -> None:
        """A section that has no effect in this config is an error, not ignored."""
        closed = self.controller.kind.closed_loop
        if not closed:  # nothing is designed: no discretization, no robustness evaluation
            defaults = {f.name: f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
                        for f in dataclasses.fields(self.controller)}
            for key in ("discretization", "uncertainty"):
                if getattr(self.controller, key) != defaults[key]:
                    raise FieldError(f"controller.{key}", f"a {self.controller.type!r} controller is not designed: "
                                                          "it has no effect (remove it)")
        if not closed and self.reference != ReferenceConfig():
            raise FieldError("reference", f"a {self.controller.type!r} controller applies its own signal and follows no "
                                          "reference: remove the reference section")
        if not self.record.enabled:
            for key in ("out_dir", "flush_s"):  # (the ring is used without a run file too)
                if written(self.record, key):
                    raise FieldError(f"record.{key}", "record.enabled is false: no run file is written, so it has no "
                                                      "effect (remove it, or enable the record)")
        ff = self.feedforward
        for key in (f.name for f in dataclasses.fields(ff)):
            if key in ("enabled", "learning", "initial_table", "accept_saturation") or not written(ff, key):
                # learning and initial_table without the feedforward: _check_learning says why; a steady state
                # beyond u_max_v is refused (and accepted) with the feedforward off too (the feedback must find it)
                continue
            if not ff.enabled:
                raise FieldError(f"feedforward.{key}", "feedforward.enabled is false: it has no effect (remove it)")
            if key.startswith("learn") and not ff.learning:
                raise FieldError(f"feedforward.{key}", "feedforward.learning is false: only the learner uses it "
                                                       "(remove it, or set learning: true)")
            if key == "learn_from" and ff.learn_from == "laser" and self.feedback == "laser":
                raise FieldError(f"feedforward.{key}", "with laser feedback the loop feeds the laser back already: "
                                                       "learn_from: laser is what it does (remove it)")
            if key == "transition_delay_s" and not self.reference.of_kind.holds_level:
                raise FieldError(f"feedforward.{key}", f"only a step's or a constant's transition is shaped with it, "
                                                       f"not a {self.reference.kind} reference's (remove it)")
        if closed and self.sweep:
            raise FieldError("sweep", "only `ieap-rt identify sweep` of an open-loop config uses it (controller type is "
                                      f"{self.controller.type!r}): remove it")

    def with_changes(self, *, why: str = "", **changes: Any) -> "ExperimentConfig":
        """A copy with top-level fields replaced (CLI overrides such as --duration), validated as the
        file is: an override cannot pass what the same value in the file would not. ``why`` names the
        override in the message (``"--duration 0.5"``)."""
        cfg = dataclasses.replace(self, **changes)
        try:
            cfg.validate()
        except FieldError as exc:
            raise ConfigError(f"{self.source or '<config>'}: {exc.key}: {exc.message}" + (f" (with {why})" if why else "")) \
                from None
        return cfg


#: At most this many samples in one run (2**40: 3.5 years at 10 kHz; int64 indices stay exact).
MAX_SAMPLES = 2**40
#: Bytes per sample in the ring (float64 per channel).
RING_ROW_BYTES = 8 * len(CHANNELS)


def max_ring_bytes() -> int:
    """The largest ring the run may allocate: a quarter of the machine's physical memory."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 4
    except (ValueError, OSError):
        return 4 << 30


def _check_learning(cfg: ExperimentConfig) -> None:
    """Learning across periods needs a feedforward, a periodic reference, and room for two of its periods
    in the ring (the learner reads a period after it ended, while the loop writes the next)."""
    ff = cfg.feedforward
    if not (ff.learning or ff.initial_table):
        return
    key = "feedforward.learning" if ff.learning else "feedforward.initial_table"
    if not ff.enabled:
        raise FieldError(key, "needs the feedforward: set feedforward.enabled true")
    period = cfg.reference.period()
    if period is None:
        key_name = cfg.reference.of_kind.period_key
        what = f"a {cfg.reference.kind} reference" + (f" without {key_name}" if key_name else "")
        raise FieldError(key, f"needs a periodic reference (a sine, or a random reference with period_s), not {what}")
    if ff.learning and 2.0 * period > cfg.record.ring_s:
        raise FieldError(key, f"a period of {period:g} s must fit twice in record.ring_s ({cfg.record.ring_s:g} s): "
                              f"raise record.ring_s to at least {2.0 * period:g} s or shorten the period")


def check_name(name: str) -> str:
    """'' if ``name`` is a usable run/controller name, else what is wrong with it (names are never paths)."""
    if not name:
        return "must not be empty"
    if len(name) > 100:
        return f"a name of {len(name)} characters is too long (at most 100)"
    if any(c in name for c in "/\\") or name.startswith("."):
        return f"{name!r} is a path, not a name (no '/', no leading '.')"
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        return f"{name!r} contains a control character"
    return ""


def merge_overrides(data: dict, overrides: Mapping[str, object]) -> dict:
    """``data`` with ``overrides`` applied: each key a dotted path (``controller.type``), each value
    replacing what is there (a mapping value replaces the whole section: ``reference`` = a new
    reference, not a blend of two kinds' keys). Returns a new mapping; ``data`` is not changed."""
    out = copy.deepcopy(data)
    for key, value in overrides.items():
        node = out
        parts = str(key).split(".")
        for i, part in enumerate(parts[:-1]):
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            elif not isinstance(nxt, dict):
                raise ConfigError(f"{key}: {'.'.join(parts[: i + 1])} is not a section")
            node = nxt
        node[parts[-1]] = copy.deepcopy(value)
    return out


@dataclass(frozen=True)
class Experiment:
    """An experiment config resolved: the config, its material read and checked (its models build),
    its rig file (``cfg.lab``) and its kinds. What design, setup and the loop take; made once per
    command by :func:`load_experiment` (a material file is then read and checked once)."""

    cfg: ExperimentConfig
    material: Material  # checked by ieap_rt.models.load_material: its models build

    @property
    def lab(self) -> LabConfig:
        """The rig file's values, with the config's single-value overrides."""
        return self.cfg.lab

    @property
    def controller_kind(self) -> Any:
        """The :class:`~ieap_rt.design.controllers.ControllerKind` of ``controller.type``."""
        return self.cfg.controller.kind

    @property
    def estimator_kind(self) -> Any:
        """The :class:`~ieap_rt.design.estimators.EstimatorKind` of ``estimator.kind`` (resolved)."""
        from .design.estimators import estimator_kind

        return estimator_kind(self.cfg.estimator.kind_name)

    @property
    def reference_kind(self) -> Any:
        """The :class:`~ieap_rt.references.ReferenceKind` of ``reference.kind``."""
        return self.cfg.reference.of_kind

    def replace(self, *, materials: dict[str, Material] | None = None, **changes: Any) -> "Experiment":
        """``dataclasses.replace(cfg, **changes)`` resolved: the material kept, or, when ``material``
        changes, the new one resolved (:func:`resolve_material`, with ``materials``)."""
        cfg = dataclasses.replace(self.cfg, **changes)
        return Experiment(cfg, self._material_for(cfg, materials))

    def with_changes(self, *, why: str = "", **changes: Any) -> "Experiment":
        """:meth:`ExperimentConfig.with_changes` (validated as the file is), the material kept."""
        cfg = self.cfg.with_changes(why=why, **changes)
        return Experiment(cfg, self._material_for(cfg, None))

    def _material_for(self, cfg: ExperimentConfig, materials: dict[str, Material] | None) -> Material:
        return self.material if cfg.material == self.cfg.material else resolve_material(cfg.material, materials)


def resolve_config(cfg: ExperimentConfig, materials: dict[str, Material] | None = None) -> Experiment:
    """A config made in code (not read from a file: a tool's, a test's) resolved: its material read
    and checked (:func:`resolve_material`)."""
    return Experiment(cfg, resolve_material(cfg.material, materials))


def resolve_material(name: str, materials: dict[str, Material] | None = None) -> Material:
    """The material ``name`` (a shipped name or a path) read and checked, once per ``materials``:
    a command that resolves several configs (a campaign) passes one mapping to all of them. The
    mapping is keyed by the file's real path, so two spellings of one file (a shipped name and its
    path, a relative and an absolute path, a link) are one material, read once."""
    from .materials import path_of
    from .models import load_material

    key = os.path.realpath(path_of(name))
    if materials is not None and key in materials:
        return materials[key]
    mat = load_material(name)
    if materials is not None:
        materials[key] = mat
    return mat


def load_experiment(path: str | Path, overrides: Mapping[str, object] | None = None, *,
                    materials: dict[str, Material] | None = None) -> Experiment:
    """Load, validate and resolve an experiment config; the material path is resolved against the
    file, the material read and checked once (``materials``: the ones this command has resolved
    already, by name or path, see :func:`resolve_material`).

    ``overrides`` (dotted key -> value, see :func:`merge_overrides`) are applied to the file's
    mapping before it is validated (the campaign's matrix uses this).

    Raises
    ------
    ConfigError
        One line naming the file, the key path and what was expected.
    """
    p = Path(path)
    data = read_yaml(p)
    if overrides:
        data = merge_overrides(data, overrides)
    if "source" in data:
        raise ConfigError(f"{p}: source: unknown key (set by the loader)")
    lab_overrides = data.pop("lab", None)
    cfg = parse(ExperimentConfig, data, source=str(p))
    # the rig file, with this config's single-value overrides; then the checks across both again
    lab = load_lab(cfg.rig, lab_overrides, source=str(p), relative_to=p)
    cfg = dataclasses.replace(cfg, lab=lab)
    try:
        cfg.validate()
    except FieldError as exc:
        raise ConfigError(f"{p}: {exc.key}: {exc.message}") from None
    material = cfg.material
    if ("/" in material or material.endswith((".yaml", ".yml"))) and not Path(material).is_absolute():
        material = str((p.parent / material))
    controller = cfg.controller
    if controller.path and not Path(controller.path).is_absolute():  # relative to the config, as material
        controller = dataclasses.replace(controller, path=str(p.parent / controller.path))
    ff = cfg.feedforward
    if ff.initial_table and not Path(ff.initial_table).is_absolute():
        ff = dataclasses.replace(ff, initial_table=str(p.parent / ff.initial_table))
    cfg = dataclasses.replace(cfg, name=cfg.name or p.stem, material=material, controller=controller, feedforward=ff,
                              source=str(p))
    bad = check_name(cfg.name)
    if bad:
        raise ConfigError(f"{p}: name: {bad}" + ("" if data.get("name") else " (the file's name; set name: to a plain name)"))
    # the material must load too: check validates the whole experiment
    try:
        mat = resolve_material(cfg.material, materials)
    except ConfigError as exc:
        text = str(exc)
        if text.startswith("material "):  # an unknown name: say where it was written
            raise ConfigError(f"{p}: material: {text.removeprefix('material ')}") from None
        raise
    bad = unreachable_reference(cfg, mat)
    if bad:
        raise ConfigError(f"{p}: reference.amplitude_mm: {bad}")
    return Experiment(cfg, mat)


def unreachable_reference(cfg: ExperimentConfig, material: Any) -> str:
    """'' if the reference is within what the rig can measure and the actuator reach, else why not.

    Beyond the laser's range the range watchdog would trip at once; beyond ``|G| x`` the amplifier's
    limit no voltage at all holds the tip there (within ``u_max_v`` but beyond it is the saturation
    watchdog's business during the run: that is a result, not a config error)."""
    import numpy as np

    from .models import actuation_response

    ref = cfg.reference
    rk = ref.of_kind
    if not cfg.controller.kind.closed_loop or not (rk.holds_level or rk.periodic_sine):
        return ""
    peak_m = (abs(ref.offset_mm) + abs(ref.amplitude_mm)) * 1e-3
    if peak_m >= cfg.lab.laser_range_m:
        return (f"a reference of {peak_m * 1e3:g} mm is at or beyond the laser's range "
                f"(+-{cfg.lab.laser_range_m * 1e3:g} mm): it cannot be measured")
    f_hz = ref.frequency_hz if rk.periodic_sine and ref.frequency_hz else 0.0
    try:
        with np.errstate(all="ignore"):
            gain = float(abs(actuation_response(material, 2j * np.pi * f_hz)))
    except Exception:  # the material's model was checked at load; a frequency response that fails says nothing
        return ""
    reach = gain * cfg.lab.amplifier_limit_v
    # a sine's amplitude at its frequency; a step's or constant's level held (offset + amplitude)
    need_m = abs(ref.amplitude_mm) * 1e-3 if f_hz else abs(ref.amplitude_mm + ref.offset_mm) * 1e-3
    if np.isfinite(reach) and need_m > reach:
        where = f"at {f_hz:g} Hz" if f_hz else "held"
        return (f"{need_m * 1e3:g} mm cannot be reached: {material.name} moves {gain * 1e3:.3g} mm/V {where}, "
                f"{reach * 1e3:.3g} mm at the amplifier's {cfg.lab.amplifier_limit_v:g} V limit")
    return ""

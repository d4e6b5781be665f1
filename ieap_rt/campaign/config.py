"""The campaign file: a matrix of experiments over a base config (``ieap-rt campaign``).

::

    name: paper                              # default: the file's stem
    base: "../{controller}_{material}.yaml"  # experiment config each run starts from, relative to
                                             # this file; {material}/{controller} are the axes' values
    plant_profile: null                      # --sim: the simulated plant's profile (sim.profile)
    pause_s: 60                              # rig: pause between two runs
    seed: 1                                  # --sim: the runs' noise seeds derive from it and the label
    matrix:                                  # blocks; each is the product of its axes
      - materials: [cpc1, ipmc2, ipmc3]      # the paper's four named axes...
        controllers: [pi, hinf]
        feedbacks: [laser, ieap]
        references:                          # name -> duration and reference section
          step: {duration_s: 15, reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}}
          sine_3hz: {duration_s: 30, reference: {kind: sine, ...}, feedforward: {accept_saturation: true}}
        axes:                                # ...and any other config key (dotted) -> its values
          estimator.leak_hz: [0.02, 0.05]

A run's label is ``controller_material_feedback_reference`` (and ``key=value`` for each further
axis); its config is the base file with ``material`` (when the base has no ``{material}``),
``controller.type`` (likewise), ``feedback``, ``duration_s``, ``reference`` (and ``feedforward``
when the entry has one) and the further axes
replaced, validated exactly as ``ieap-rt check`` would. Every run config is loaded before anything
runs: a typo anywhere is one line and exit 2.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from ..config import dump_yaml, param, parse, read_yaml, written
from ..design.feedforward import FeedforwardConfig
from ..errors import ConfigError
from ..experiment_config import Experiment, ExperimentConfig, check_name, load_experiment, resolve_material
from ..references import ReferenceConfig

__all__ = ["CampaignConfig", "BlockConfig", "RunSpec", "PlannedRun", "load_campaign"]


@dataclass(frozen=True, kw_only=True)
class RunSpec:
    """One entry of a block's ``references``: how long, and what to follow."""

    duration_s: float = param(gt=0, unit="s", doc="planned duration of the run")
    reference: ReferenceConfig = param(doc="the experiment's reference section")
    feedforward: FeedforwardConfig | None = param(
        None, doc="the experiment's feedforward section for this reference (e.g. accept_saturation, where its steady "
                  "state needs more than u_max_v on some material); null: the base's")


@dataclass(frozen=True, kw_only=True)
class BlockConfig:
    """One block of the matrix: every combination of its axes is a run."""

    materials: tuple[str, ...] | None = param(None, doc="material names (or paths); null: the base's")
    controllers: tuple[str, ...] | None = param(None, doc="controller types; null: the base's")
    feedbacks: tuple[Literal["laser", "ieap"], ...] | None = param(None, doc="null: the base's")
    references: dict = param(doc="reference name -> {duration_s, reference, feedforward}")
    axes: dict = param(default_factory=dict, doc="further axes: dotted config key -> list of values")


@dataclass(frozen=True, kw_only=True)
class CampaignConfig:
    """A campaign: a matrix of experiments over a base config."""

    name: str = param("", doc="default: the file's stem")
    base: str = param(doc="experiment config (relative to this file); may contain {material} and {controller}")
    plant_profile: str | None = param(None, doc="--sim: the simulated plant's profile (sim.profile); null: its default")
    pause_s: float = param(60.0, ge=0, le=86_400, unit="s", doc="rig: pause between two runs (the materials relax; at most a day)")
    seed: int = param(1, ge=0, doc="--sim: base of the runs' noise seeds")
    matrix: tuple[BlockConfig, ...] = param(doc="blocks of runs")
    source: str = param("", doc="set by the loader")


@dataclass(frozen=True)
class PlannedRun:
    """One run of the campaign, validated."""

    label: str
    block: int
    material: str
    controller: str
    feedback: str
    reference_name: str
    axes: tuple[tuple[str, Any], ...]
    exp: Experiment  # its config resolved (its material read once for the whole campaign)
    design_name: str  # the name under which its controller is designed and cached

    @property
    def cfg(self) -> ExperimentConfig:
        return self.exp.cfg

    @property
    def duration_s(self) -> float:
        return self.cfg.duration_s

    def seed(self, base: int) -> int:
        """The sim noise seed of this run: the campaign's seed and the label (the same every time)."""
        return (base * 1_000_003 + zlib.crc32(self.label.encode())) % (1 << 31)


_SAFE = re.compile(r"[^A-Za-z0-9._=-]+")


def _controller_types() -> tuple[str, ...]:
    """The controller types a config accepts: the registered kinds (ieap_rt.design.controllers)."""
    from ..design.controllers import kind_names

    return tuple(kind_names())


def _known_material(name: str, where: str, base_dir: Path, materials: dict[str, Any]) -> None:
    path = name if ("/" not in name and not name.endswith((".yaml", ".yml"))) else str(base_dir / name)
    try:
        resolve_material(path, materials)
    except ConfigError as exc:
        raise ConfigError(f"{where}: unknown material {name!r} ({exc})") from None


def _axis_without_effect(key: str, block: BlockConfig) -> str:
    """'' if the further axis ``key`` changes the runs, else why it does not (the block's own axes and
    the campaign set these keys after it, or never read them)."""
    top = key.split(".")[0]
    if key == "name":
        return "every run is named by its label: the axis has no effect (remove it)"
    if top == "record":
        return "a campaign writes every run file under its --out directory: the axis has no effect (remove it)"
    if key == "feedforward" and any(isinstance(spec, dict) and "feedforward" in spec for spec in block.references.values()):
        return "a reference entry's feedforward is set for its runs, and the axis would replace it (set it there)"
    own = {"duration_s": "references' duration_s", "reference": "references", "feedback": "feedbacks",
           "material": "materials", "controller.type": "controllers", "controller": "controllers"}
    if key in own and (key in ("duration_s", "reference") or getattr(block, own[key].split("'")[0]) is not None):
        return f"the block's {own[key]} set it for every run: the axis would replace them (use {own[key]})"
    return ""


def load_campaign(path: str | Path) -> tuple[CampaignConfig, list[PlannedRun]]:
    """Load a campaign file and every run config it names (nothing runs).

    Raises
    ------
    ConfigError
        One line: an unknown material or controller, an empty matrix, a base config that does not
        exist, a run config that does not validate (with the run's label), two runs with one label.
    """
    p = Path(path)
    data = read_yaml(p)
    if "source" in data:
        raise ConfigError(f"{p}: source: unknown key (set by the loader)")
    camp = parse(CampaignConfig, data, source=str(p))
    camp = dataclasses.replace(camp, name=camp.name or p.stem, source=str(p))
    bad = check_name(camp.name)  # the default output directory's name
    if bad:
        raise ConfigError(f"{p}: name: {bad}" + ("" if data.get("name") else " (the file's name; set name: to a plain name)"))
    if not camp.matrix:
        raise ConfigError(f"{p}: matrix: empty: no experiment to run")
    ctypes = _controller_types()
    runs: list[PlannedRun] = []
    seen: dict[str, int] = {}
    materials: dict[str, Any] = {}  # each material file read and checked once for the whole campaign
    templated = {"material": "{material}" in camp.base, "controller": "{controller}" in camp.base}
    for bi, block in enumerate(camp.matrix):
        where = f"{p}: matrix[{bi}]"
        specs: dict[str, RunSpec] = {}
        if not block.references:
            raise ConfigError(f"{where}.references: empty: no experiment to run")
        for name, spec in block.references.items():
            specs[str(name)] = parse(RunSpec, spec, source=str(p), path=f"matrix[{bi}].references.{name}")
        for key, values in block.axes.items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"{where}.axes.{key}: expected a non-empty list of values, got {values!r}")
            odd = next((v for v in values if v is not None and not isinstance(v, (str, int, float, bool))), False)
            if odd is not False:  # a run's label and the report's tables are keyed by the values
                raise ConfigError(f"{where}.axes.{key}: {odd!r} is not a single value (a number, a string, true, false or "
                                  "null): give one dotted key per value, e.g. estimator.kind")
            bad = _axis_without_effect(str(key), block)
            if bad:
                raise ConfigError(f"{where}.axes.{key}: {bad}")
        for axis, values in (("materials", block.materials), ("controllers", block.controllers),
                             ("feedbacks", block.feedbacks)):
            if values is not None and not values:
                raise ConfigError(f"{where}.{axis}: empty list: no experiment to run")
        for k in ("material", "controller"):
            if templated[k] and getattr(block, k + "s") is None:
                raise ConfigError(f"{where}.{k}s: missing: the base {camp.base!r} needs a {k}")
        for m in block.materials or ():
            _known_material(m, f"{where}.materials", p.parent, materials)
        for c in block.controllers or ():
            if ctypes and c not in ctypes:
                raise ConfigError(f"{where}.controllers: unknown controller {c!r}; known: {', '.join(ctypes)}")
        extra = list(block.axes.items())
        for m, c, fb, (rname, spec), *vals in itertools.product(
            block.materials or (None,), block.controllers or (None,), block.feedbacks or (None,),
            specs.items(), *[v for _, v in extra],
        ):
            base = p.parent / camp.base.format(material=m or "", controller=c or "")
            if not base.is_file():
                raise ConfigError(f"{where}: base config {base}: no such file (material {m!r}, controller {c!r})")
            ov: dict[str, Any] = {"duration_s": spec.duration_s,
                                  "reference": block.references[rname]["reference"]}
            if spec.feedforward is not None:
                ov["feedforward"] = block.references[rname]["feedforward"]
            if m is not None and not templated["material"]:
                ov["material"] = m if "/" not in m else str((p.parent / m).resolve())
            if c is not None and not templated["controller"]:
                ov["controller.type"] = c
            if fb is not None:
                ov["feedback"] = fb
            axes = tuple((k, v) for (k, _), v in zip(extra, vals))
            ov.update(dict(axes))
            try:
                exp = load_experiment(base, ov, materials=materials)
                cfg = exp.cfg
                if not cfg.record.enabled:
                    raise ConfigError(f"{base}: record.enabled: false, but a campaign records every run (its "
                                      "analysis reads the run files): remove it")
                if written(cfg.record, "out_dir"):
                    raise ConfigError(f"{base}: record.out_dir: a campaign writes every run file under its --out "
                                      "directory: the key has no effect here (remove it, or give --out)")
            except ConfigError as exc:
                what = "/".join(str(x) for x in (c, m, fb, rname, *[f"{k}={v}" for k, v in zip(block.axes, vals)])
                                if x is not None)
                raise ConfigError(f"{where}: run {what}: {exc}") from None
            mat = m or Path(cfg.material).stem
            ctl = c or cfg.controller.type
            label = "_".join([ctl, Path(mat).stem, cfg.feedback, rname] + [f"{k}={v}" for k, v in axes])
            label = _SAFE.sub("-", label)
            bad = check_name(label)  # the label names the run's directory and its run files
            if bad:
                raise ConfigError(f"{where}: run label: {bad}: shorten the reference name or the axes' values")
            if label in seen:
                raise ConfigError(f"{where}: run {label!r} is also in matrix[{seen[label]}]: labels must be unique")
            seen[label] = bi
            # a controller is designed once per material and controller section (and loop rate and
            # limit), cached under ieap-rt design's name for it (runs/controllers/<ctl>_<mat>.npz)
            design = f"{ctl}_{Path(mat).stem}"
            if axes:
                what = dump_yaml(cfg.controller) + repr((cfg.rate_hz, cfg.u_max_v))
                design += f"-{zlib.crc32(what.encode()):08x}"
            exp = exp.replace(name=label)
            runs.append(PlannedRun(label, bi, str(mat), str(ctl), cfg.feedback, rname, axes, exp, design))
    return camp, runs

"""Does HEAD behave as BASE did? Every shipped config's outputs, compared between two commits.

A refactor must not change what the program computes; this shows it does not (or where it does)
without re-running hours of campaigns. Each commit is checked out into its own git worktree and run
with ``PYTHONPATH`` at that tree (this venv's dependencies; the commit's own code, which the tool
verifies before it compares anything) in its own working directory and design cache. For every
config of ``configs/`` (and ``configs/materials/``, ``configs/rig/``, ``configs/campaigns/``) that
both commits ship under the same name, it compares:

- ``ieap-rt check CONFIG``: the text and the exit code;
- ``ieap-rt model MATERIAL``: the text (materials);
- ``ieap-rt design CONFIG --json``: every number, by its JSON path (experiments);
- ``ieap-rt run CONFIG --sim --seed S --no-realtime --duration D --out DIR``: every dataset of the
  run file, array by array (exactly; NaN equals NaN), and the root attributes; the timing channels
  (``compute_ns``, ``lateness_ns``) and the attributes that hold a time or a path are listed, not
  compared;
- ``ieap-rt report RUN --json``: every metric.

The shipped configs are 1 mm steps on the ``instruments`` profile; beside them it runs variants on
the ``rig`` profile (``VARIANTS``: a 1 Hz sine, a random reference, learning at 3 Hz, an open-loop
step), so that the paths the campaigns, docs/tracking.md and docs/observer.md measure are compared
too. A figure of docs/ whose command goes through outputs that are identical holds for HEAD as
measured at BASE. Usage (10-20 minutes on this 2-core machine; niced, it runs ~150 processes)::

    nice -n 10 python3 tools/same_behaviour.py 2349072 --known @config_yaml.realtime     # against HEAD
    nice -n 10 python3 tools/same_behaviour.py 3eeb4fd main --configs hinf_ipmc2 --variants hinf_ipmc2@rig-sine-1hz
    python3 tools/same_behaviour.py OUT.json --print -v           # the verdicts of an earlier --json OUT.json

A difference within numerics (relative 1e-6 of the value, or of an array's largest; or 1e-15
absolute, a zero's rounding) is reported as such, with the largest: the same operations in another
order or another matrix exponential, which no figure of docs/ (4 digits at most) can show. Exit 0
when every compared output is identical, equal within numerics or a ``--known`` (intended)
difference, 1 when any differs beyond
(each such difference printed with its size; ``-v`` prints the numerics too), 2 on bad arguments
(an unknown commit, a config not shipped by both).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Channels whose values are the machine's timing, not the program's result.
TIMING_DATASETS = {"compute_ns", "lateness_ns"}
#: Root attributes that hold a wall-clock time, a duration of the process or a path.
TIMING_ATTRS = {"start_utc", "end_utc", "wall_s", "compute_p50_ns", "compute_p99_ns", "compute_max_ns",
                "compute_p999_ns", "late_samples", "lateness_max_ns", "config_path", "run_path", "host",
                "python", "versions", "git_commit", "code_version", "stats", "hostname", "pid"}
#: A difference this small is numerics (the same operations in another order, another matrix
#: exponential), not behaviour: relative to the value (an array's largest), or absolute in SI units (a
#: zero's rounding). No figure of docs/ is given to more than 4 digits.
ROUNDING_REL, ROUNDING_ABS = 1e-6, 1e-15
ROUNDING = " [numerics]"
KNOWN = " [known]"
#: Runs beside each shipped config's own, so that the paths the campaigns and docs/tracking.md
#: measure are compared too (the shipped configs are 1 mm steps on the ``instruments`` profile):
#: a sine, a random reference and learning across periods on the ``rig`` profile, and an
#: open-loop step (the identification's records). A variant replaces the config's reference and
#: controller where it gives them and merges its other sections into the config's.
SINE_1HZ = {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": 1.0, "start_s": 0.0}
VARIANTS: dict[str, dict[str, dict]] = {
    "rig-sine-1hz": {"reference": SINE_1HZ, "sim": {"profile": "rig"}},
    "rig-random-0.1-4hz": {"reference": {"kind": "random", "band_hz": [0.1, 4.0], "peak_mm": 1.0, "seed": 2018},
                           "sim": {"profile": "rig"}, "feedforward": {"accept_saturation": True}},
    "rig-learning-3hz": {"reference": {**SINE_1HZ, "frequency_hz": 3.0}, "sim": {"profile": "rig"},
                         "feedforward": {"learning": True}},
    # the material with a measured input curve (3 tanh(V/3) at 8 knots, the rig profile's knee), the
    # plant the shipped material's: the path of docs/tracking.md's "identified curve" figures
    "rig-curve-sine-3hz": {"input_curve": True, "reference": {**SINE_1HZ, "frequency_hz": 3.0},
                           "sim": {"profile": "rig"}},
    "rig-open-step": {"controller": {"type": "open_loop", "open_loop": {"signal": "step", "amplitude_v": 1.5,
                                                                         "start_s": 0.5}},
                      "reference": None, "feedback": None, "sim": {"profile": "rig"}},
}
#: The configs each variant runs on (default); ``--variants`` names others.
VARIANT_CONFIGS = {"rig-sine-1hz": ("hinf_cpc1", "hinf_ipmc2", "hinf_ipmc3", "hinf_ipmc2_observer", "pi_ipmc2"),
                   "rig-random-0.1-4hz": ("hinf_ipmc2", "hinf_ipmc3"),
                   "rig-learning-3hz": ("hinf_ipmc2", "hinf_ipmc3"),
                   "rig-curve-sine-3hz": ("hinf_ipmc3",),
                   "rig-open-step": ("hinf_ipmc2",)}
CURVE_KNOTS_V = (0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
CLI = "import sys; from ieap_rt.cli import main; sys.exit(main())"


def _die(message: str) -> None:
    print(f"same_behaviour: error: {message}", file=sys.stderr)
    raise SystemExit(2)


class Tree:
    """One commit checked out and run with PYTHONPATH at it, in its own working directory."""

    def __init__(self, rev: str, role: str, scratch: Path, made: list[Tree]) -> None:
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                             capture_output=True, text=True).stdout.strip()
        if not sha:
            _die(f"{rev}: not a commit of {ROOT}")
        self.rev, self.sha = rev, sha
        self.path = scratch / f"tree-{sha[:10]}"
        self.work = scratch / f"{role}-{sha[:10]}"  # its own, also when BASE and HEAD are one commit
        if not self.path.exists():
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet", str(self.path), sha],
                           check=True)
        made.append(self)  # removed at the end, also when the import check below fails
        # The package maps drivers/ and configs/ under ieap_rt (pyproject's package-dir); this venv's
        # editable finder would otherwise import them from the tree it was installed from.
        for sub in ("drivers", "configs"):
            link = self.path / "ieap_rt" / sub
            if not link.exists():
                link.symlink_to(Path("..") / sub)
        self.work.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ, PYTHONPATH=str(self.path), IEAP_RT_CACHE_DIR=str(self.work / "cache"),
                        MPLBACKEND="Agg")
        self._verify_imports()

    def _verify_imports(self) -> None:
        code = ("import ieap_rt, ieap_rt.cli, ieap_rt.drivers.sim as s, ieap_rt.configs as c; "
                "print(ieap_rt.__file__); print(s.__file__); print(list(c.__path__)[0])")
        out = self.python(["-c", code]).stdout.split()
        root = str(self.path.resolve())
        if len(out) != 3 or not all(str(Path(p).resolve()).startswith(root) for p in out):
            _die(f"{self.rev}: the code imported is not the tree's ({out} outside {root})")

    def python(self, args: list[str]) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, *args], cwd=self.work, env=self.env, capture_output=True,
                              text=True, timeout=900)

    def cli(self, args: list[str]) -> subprocess.CompletedProcess[str]:
        return self.python(["-c", CLI, *args])

    def text(self, proc: subprocess.CompletedProcess[str]) -> str:
        """What a command said, with this tree's and work directory's paths made neutral."""
        return self.neutral(f"exit {proc.returncode}\n{proc.stdout}{proc.stderr}")

    def neutral(self, text: str) -> str:
        for path, name in ((self.work, "<work>"), (self.path, "<tree>")):
            text = text.replace(str(path), name)
        return text


def _variant(config: Path, label: str) -> Path:
    """The config with a variant's changes, written beside the tree's configs (its paths stay valid)."""
    import yaml

    doc = yaml.safe_load(config.read_text())
    folder = config.parent / "_same_behaviour"
    folder.mkdir(exist_ok=True)
    for key, value in VARIANTS[label].items():
        if key == "input_curve":
            material = doc["material"]
            text = (config.parent / "materials" / f"{material}.yaml").read_text()
            n = [round(3.0 * math.tanh(v / 3.0), 6) for v in CURVE_KNOTS_V]
            (folder / f"{material}_curve.yaml").write_text(
                f"{text.rstrip()}\ninput_curve_v: {list(CURVE_KNOTS_V)}\ninput_curve_n_v: {n}\n")
            doc["material"] = f"{material}_curve.yaml"
            doc.setdefault("sim", {})["plant_material"] = material
        elif value is None:
            doc.pop(key, None)
        elif isinstance(value, dict) and isinstance(doc.get(key), dict) and key not in ("reference", "controller"):
            doc[key] = {**doc[key], **value}
        else:
            doc[key] = value
    path = folder / f"{config.stem}@{label}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _configs(tree: Path) -> dict[str, Path]:
    found = {}
    for sub in ("", "materials/", "rig/", "campaigns/"):
        for p in sorted((tree / "configs" / sub).glob("*.yaml")):
            found[sub + p.stem] = p
    return found


def _diff_json(a: object, b: object, path: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: {'only in HEAD' if k not in a else 'only in BASE'}")
            else:
                _diff_json(a[k], b[k], f"{path}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _diff_json(x, y, f"{path}[{i}]", out)
    elif isinstance(a, float) and isinstance(b, float) and (a == b or (math.isnan(a) and math.isnan(b))):
        return
    elif a != b:
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            rel = abs(a - b) / max(abs(a), abs(b), 1e-300)
            out.append(f"{path}: {a!r} -> {b!r} (rel {rel:.1e})")
        else:
            out.append(f"{path}: {_short(a)} -> {_short(b)}")


def _short(x: object) -> str:
    s = json.dumps(x) if not isinstance(x, str) else repr(x)
    return s if len(s) <= 80 else s[:77] + "..."


def _diff_text(a: str, b: str) -> list[str]:
    if a == b:
        return []
    la, lb = a.splitlines(), b.splitlines()
    out = []
    for i in range(max(len(la), len(lb))):
        x = la[i] if i < len(la) else "<none>"
        y = lb[i] if i < len(lb) else "<none>"
        if x != y:
            out.append(f"line {i + 1}: {x[:110]!r} -> {y[:110]!r}")
    return out[:12] + ([f"... {len(out) - 12} more lines"] if len(out) > 12 else [])


def _diff_h5(a: Path, b: Path, ta: Tree, tb: Tree) -> tuple[list[str], list[str]]:
    """Differences between two run files: (differing datasets and attributes, not compared)."""
    import h5py
    import numpy as np

    out: list[str] = []
    skipped: list[str] = []
    with h5py.File(a, "r", swmr=True) as fa, h5py.File(b, "r", swmr=True) as fb:
        def items(f: h5py.File) -> dict[str, h5py.Dataset]:
            d: dict[str, h5py.Dataset] = {}
            f.visititems(lambda name, obj: d.__setitem__(name, obj) if isinstance(obj, h5py.Dataset) else None)
            return d

        da, db = items(fa), items(fb)
        for name in sorted(set(da) | set(db)):
            if name not in da or name not in db:
                out.append(f"/{name}: only in {'HEAD' if name not in da else 'BASE'}")
                continue
            if name.rsplit("/", 1)[-1] in TIMING_DATASETS:
                skipped.append(f"/{name}")
                continue
            x, y = np.asarray(da[name][()]), np.asarray(db[name][()])
            if x.shape != y.shape:
                out.append(f"/{name}: shape {x.shape} -> {y.shape}")
            elif x.dtype.kind in "fc":
                same = (x == y) | (np.isnan(x) & np.isnan(y))
                if not same.all():
                    bad = np.flatnonzero(~same.ravel())
                    dx = np.abs(x.ravel()[bad] - y.ravel()[bad])
                    scale = max(float(np.nanmax(np.abs(x))) if x.size else 0.0, 1e-300)
                    worst = float(np.nanmax(dx)) if np.isfinite(dx).any() else math.inf
                    out.append(f"/{name}: {bad.size} of {x.size} values differ, first at {bad[0]}, "
                               f"max |diff| {worst:.3g} ({worst / scale:.1e} of max |BASE|)")
            elif not np.array_equal(x, y):
                bad = np.flatnonzero(x.ravel() != y.ravel()) if x.size else []
                out.append(f"/{name}: {len(bad)} of {x.size} values differ" + (f", first at {bad[0]}" if len(bad) else ""))
        for name in sorted(set(fa.attrs) | set(fb.attrs)):
            if name in TIMING_ATTRS:
                skipped.append(f"@{name}")
            elif name not in fa.attrs or name not in fb.attrs:
                out.append(f"@{name}: only in {'HEAD' if name not in fa.attrs else 'BASE'}")
            else:
                va, vb = _attr(fa.attrs[name], ta), _attr(fb.attrs[name], tb)
                sub: list[str] = []
                _diff_json(va, vb, f"@{name}", sub)
                out.extend(sub)
    return out, skipped


def _attr(v: object, tree: Tree) -> object:
    """An attribute as data: JSON and YAML texts parsed, the tree's paths made neutral."""
    import numpy as np
    import yaml

    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, str):
        v = tree.neutral(v)
        try:
            return json.loads(v)
        except ValueError:
            pass
        try:
            parsed = yaml.safe_load(v)
        except yaml.YAMLError:
            return v
        return parsed if isinstance(parsed, (dict, list)) else v
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _rel(diff: str) -> float:
    """The relative size a difference's line gives ("(rel 2.1e-11)", "(3.0e-14 of max |BASE|)")."""
    for marker in ("(rel ", "("):
        i = diff.rfind(marker)
        if i >= 0:
            try:
                return float(diff[i + len(marker):].split()[0].rstrip(")"))
            except ValueError:
                continue
    return 0.0


def _run_file(d: Path) -> Path | None:
    files = sorted(d.glob("*.h5"))
    return files[0] if files else None


def compare(base: Tree, head: Tree, name: str, pa: Path, pb: Path, args: argparse.Namespace) -> dict:
    """Every comparison for one config: {step: [differences]} (an empty list: identical)."""
    res: dict[str, list[str]] = {}
    kind = "material" if name.startswith("materials/") else "other" if "/" in name else "experiment"
    if "@" in name:
        label = name.split("@", 1)[1]
        pa, pb = _variant(pa, label), _variant(pb, label)
    ra, rb = base.cli(["check", str(pa)]), head.cli(["check", str(pb)])
    res["check"] = _diff_text(base.text(ra), head.text(rb))
    if kind == "material":
        res["model"] = _diff_text(base.text(base.cli(["model", str(pa)])), head.text(head.cli(["model", str(pb)])))
    if kind != "experiment":
        return res
    ja, jb = base.cli(["design", str(pa), "--json"]), head.cli(["design", str(pb), "--json"])
    try:
        diffs: list[str] = []
        _diff_json(json.loads(ja.stdout), json.loads(jb.stdout), "design", diffs)
        res["design --json"] = diffs
    except ValueError:
        res["design --json"] = _diff_text(base.text(ja), head.text(jb))
    runs = []
    for t, p in ((base, pa), (head, pb)):
        out = t.work / "runs" / name.replace("@", "_")
        shutil.rmtree(out, ignore_errors=True)
        proc = t.cli(["run", str(p), "--sim", "--seed", str(args.seed), "--no-realtime",
                      "--duration", str(args.duration), "--out", str(out)])
        runs.append((t, proc, _run_file(out)))
    (_, pra, fa), (_, prb, fb) = runs
    if fa is None and fb is None and pra.returncode == prb.returncode:
        res["run"] = _diff_text(base.text(pra), head.text(prb))  # both refused it: what they said
        return res
    if pra.returncode != prb.returncode or fa is None or fb is None:
        res["run"] = [f"exit {pra.returncode} -> {prb.returncode}; run file {fa is not None} -> {fb is not None}"]
        res["run"] += _diff_text(base.text(pra), head.text(prb))
        return res
    res["run"], skipped = _diff_h5(fa, fb, base, head)
    res["not compared (timing, paths)"] = skipped
    rpa = base.cli(["report", str(fa), "--json", "--out", str(base.work / "report")])
    rpb = head.cli(["report", str(fb), "--json", "--out", str(head.work / "report")])
    try:
        diffs = []
        da, db = json.loads(rpa.stdout), json.loads(rpb.stdout)
        for d in (da, db):
            for r in d:
                r.pop("run", None)
        _diff_json(da, db, "report", diffs)
        res["report --json"] = diffs
    except ValueError:
        res["report --json"] = _diff_text(base.text(rpa), head.text(rpb))
    return res


def _numerics(diff: str) -> bool:
    """Whether a difference's line gives a size within numerics (ROUNDING_REL, ROUNDING_ABS)."""
    import re

    m = re.search(r": (\S+) -> (\S+) \(rel ([0-9.e+-]+)(?:, abs [0-9.e+-]+)?\)$", diff)
    if m:
        try:
            return float(m[3]) <= ROUNDING_REL or abs(float(m[1]) - float(m[2])) <= ROUNDING_ABS
        except ValueError:
            return False
    m = re.search(r"max \|diff\| ([0-9.e+-]+|inf|nan) \(([0-9.e+-]+|inf|nan) of max \|BASE\|\)$", diff)
    return bool(m) and (float(m[2]) <= ROUNDING_REL or float(m[1]) <= ROUNDING_ABS)


def _mark(res: dict[str, list[str]], known: list[str]) -> None:
    """Tag each difference: within numerics, or named by a --known prefix (an intended change)."""
    for k, diffs in res.items():
        res[k] = [d if d.endswith((ROUNDING, KNOWN)) else d + ROUNDING if _numerics(d)
                  else d + KNOWN if any(d.startswith(p) for p in known) else d for d in diffs]


def _beyond(d: str) -> bool:
    return not d.endswith(ROUNDING) and not d.endswith(KNOWN)


def say(name: str, res: dict[str, list[str]], verbose: bool) -> None:
    """One config's verdict, and its differences beyond numerics (all of them with ``verbose``)."""
    steps = [k for k in res if not k.startswith("not compared")]
    differ = [k for k in steps if any(_beyond(d) for d in res[k])]
    rounding = [k for k in steps if any(d.endswith(ROUNDING) for d in res[k])]
    known = [k for k in steps if any(d.endswith(KNOWN) for d in res[k])]
    worst = max((r for k in rounding for d in res[k] if d.endswith(ROUNDING) and (r := _rel(d)) <= ROUNDING_REL),
                default=0.0)
    parts = (["DIFFERS in " + ", ".join(differ)] if differ else []) + \
        ([f"equal within numerics (largest {worst:.0e} relative) in " + ", ".join(rounding)] if rounding else []) + \
        (["known differences in " + ", ".join(known)] if known else [])
    verdict = "; ".join(parts) or "identical"
    print(f"{name}: {verdict} (compared: {', '.join(steps)})", flush=True)
    for k in steps:
        for line in res[k]:
            if verbose or _beyond(line):
                print(f"    {k}: {line}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("base", help="the commit the figures were measured at")
    ap.add_argument("head", nargs="?", default="HEAD", help="the commit to check (default HEAD)")
    ap.add_argument("--configs", nargs="+", metavar="NAME",
                    help="config names (hinf_ipmc2, materials/ipmc2, campaigns/quick; default: every one both ship)")
    ap.add_argument("--variants", nargs="*", metavar="CONFIG@VARIANT",
                    help=f"runs with a variant of a config (variants: {', '.join(VARIANTS)}; default: "
                    "each variant on its configs with the default --configs, none with --configs)")
    ap.add_argument("--duration", type=float, default=3.0, help="seconds of each simulated run (default 3)")
    ap.add_argument("--seed", type=int, default=1, help="the simulated runs' seed (default 1)")
    ap.add_argument("--scratch", type=Path,
                    help="where the runs go, kept (default: a temp dir, removed); the worktrees are removed")
    ap.add_argument("--json", type=Path, metavar="FILE", help="also write every difference as JSON")
    ap.add_argument("--known", nargs="+", default=[], metavar="PREFIX",
                    help="differences that start with PREFIX are intended (reported, not failing), e.g. "
                    "'@config_yaml.realtime' for new defaults of keys a free-running run does not use")
    ap.add_argument("-v", "--verbose", action="store_true", help="also print the differences within numerics")
    ap.add_argument("--print", dest="again", action="store_true",
                    help="BASE is the --json FILE of an earlier call: print its verdicts again (compares nothing)")
    args = ap.parse_args(argv)
    if args.again:
        try:
            saved = json.loads(Path(args.base).read_text())
            for name, res in saved["results"].items():
                _mark(res, args.known)
                say(name, res, args.verbose)
        except (OSError, ValueError, KeyError, AttributeError) as exc:
            _die(f"{args.base}: not the --json output of this tool ({exc})")
        return 0
    if not (0 < args.duration <= 600) or not (0 <= args.seed < 2**63):
        _die("--duration must be within (0, 600] s and --seed within 0..2**63-1")
    # a SIGTERM or SIGHUP still removes the worktrees (the finally below), as Ctrl-C does
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda signum, _frame: sys.exit(128 + signum))
    scratch = args.scratch or Path(tempfile.mkdtemp(prefix="same_behaviour-"))
    scratch.mkdir(parents=True, exist_ok=True)
    trees: list[Tree] = []
    try:
        base, head = Tree(args.base, "base", scratch, trees), Tree(args.head, "head", scratch, trees)
        ca, cb = _configs(base.path), _configs(head.path)
        names = args.configs or sorted(set(ca) & set(cb))
        if args.variants is None:
            args.variants = [f"{c}@{v}" for v, cs in VARIANT_CONFIGS.items() for c in cs if not args.configs]
        for v in args.variants:
            config, _, label = v.partition("@")
            if label not in VARIANTS:
                _die(f"--variants {v}: not CONFIG@VARIANT with VARIANT one of {', '.join(VARIANTS)}")
            for shipped in (ca, cb):
                if config in shipped:
                    shipped[v] = shipped[config]
        names = names + args.variants
        unknown = [n for n in names if n not in ca or n not in cb]
        if unknown:
            _die(f"not shipped by both commits: {', '.join(unknown)}")
        print(f"BASE {base.rev} = {base.sha[:10]}, HEAD {head.rev} = {head.sha[:10]}; "
              f"runs: --sim --seed {args.seed} --no-realtime --duration {args.duration:g}")
        for only, label in ((set(ca) - set(cb), "BASE"), (set(cb) - set(ca), "HEAD")):
            if only and not args.configs:
                print(f"only in {label} (not compared): {', '.join(sorted(only))}")
        results = {}
        for name in names:
            results[name] = compare(base, head, name, ca[name], cb[name], args)
            _mark(results[name], args.known)
            say(name, results[name], args.verbose)
        if args.json:
            args.json.write_text(json.dumps({"base": base.sha, "head": head.sha, "duration_s": args.duration,
                                             "seed": args.seed, "results": results}, indent=1))
        return 1 if any(_beyond(d) for r in results.values() for k, v in r.items()
                        if not k.startswith("not compared") for d in v) else 0
    finally:
        for t in {t.path: t for t in trees}.values():
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(t.path)],
                           capture_output=True)
        if args.scratch is None:
            shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())

"""The ``ieap-rt`` command: argument parsing only; the work is done in the rest of the package.

Exit codes: 0 success; 2 a user error (bad config, design failure, missing driver, unwritable
output) with one line on stderr; the run's own codes for ``run`` and for a command whose run was
stopped (:class:`~ieap_rt.errors.RunAborted`: 130 for Ctrl-C, 128 + S for signal S; see
:mod:`ieap_rt.runner.exitcodes`); ``campaign``'s own (:mod:`ieap_rt.campaign.command`).
"""

from __future__ import annotations

import os

# Before numpy loads: one BLAS thread. Every matrix here is at most ~20 x 20, where OpenBLAS's
# threads only cost: on this 2-core machine they made `ieap-rt design` 1.7x slower (2.5 s -> 1.45 s)
# and their spinning would steal CPU from the loop. A user's explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from typing import NoReturn  # noqa: E402

from . import __version__  # noqa: E402
from .errors import IeapError, RunAborted, UsageError  # noqa: E402

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``ieap-rt: error: argument --seed: ...``), exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"ieap-rt: error: {message.splitlines()[0] if message else 'bad arguments'} (see {self.prog} -h)\n")


def _finite(text: str) -> float:
    """A number argument: a float, finite (nan and inf are typos here); ranges are the commands' checks."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def _integer(low: int, high: int, what: str = ""):
    """An integer argument from ``low`` to ``high`` (``what`` says why the bound)."""

    def integer(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be an integer from {low} to {what or high}, got {text}")
        return value

    return integer


#: seeds are recorded as signed 64-bit integers (run files, sweep files)
_seed = _integer(0, 2**63 - 1, "2**63-1")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command."""
    ap = _Parser(prog="ieap-rt", description="Closed-loop IEAP sensor-actuator experiments.")
    ap.add_argument("--version", action="version", version=f"ieap-rt {__version__}")
    ap.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("check", help="validate a config file (material or experiment)")
    p.add_argument("config", help="YAML file")

    p = sub.add_parser("model", help="key figures of a material's actuation and sensing models")
    p.add_argument("material", help="shipped material name (cpc1, ipmc2, ipmc3) or a YAML path")
    p.add_argument("--leak-hz", type=_finite, default=None, help="estimator's leaky-integrator corner")
    p.add_argument("--plot", metavar="FILE.png", help="draw the Bode plots of G, H and F*H")

    p = sub.add_parser("design", help="design and discretize the controller of an experiment config")
    p.add_argument("config", help="experiment YAML")
    p.add_argument("--out", metavar="FILE", help="controller artifact (.npz) to write")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")

    p = sub.add_parser("run", help="run an experiment (on the rig, or simulated with --sim)")
    p.add_argument("config", help="experiment YAML")
    p.add_argument("--sim", action="store_true", help="use the simulated plant instead of the rig")
    p.add_argument("--duration", type=_finite, metavar="S", help="override duration_s")
    rt = p.add_mutually_exclusive_group()
    rt.add_argument("--realtime", dest="realtime", action="store_true", default=None, help="pace at the loop rate")
    rt.add_argument("--no-realtime", dest="realtime", action="store_false", help="run as fast as possible")
    p.add_argument("--out", metavar="DIR", help="directory of the run file (default: record.out_dir)")
    p.add_argument("--seed", type=_seed, default=None, help="seed of the simulated noise and drift")
    p.add_argument("--no-record", action="store_true", help="do not write a run file")
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="also write the generated loop's source beside the run file (NAME.loop.py); tracebacks")
    _view_args(p)

    p = sub.add_parser("bench", help="per-sample compute time of the full closed loop (simulated plant)")
    p.add_argument("--config", default=None, help="experiment YAML (default: the shipped hinf_ipmc2)")
    p.add_argument("--steps", type=int, default=200_000)
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("info", help="one-screen summary of a run file")
    p.add_argument("run", help="run file (.h5)")

    _identify_parser(sub)

    p = sub.add_parser("report", help="the paper's metrics and figures from run files")
    p.add_argument("runs", nargs="+", metavar="RUN.h5", help="run files")
    p.add_argument("--out", metavar="DIR", help="directory of the figures (default: report/)")
    p.add_argument("--json", action="store_true", help="one JSON object per run, in an array, on stdout")

    p = sub.add_parser("campaign", help="run a matrix of experiments and report them as the paper's tables")
    p.add_argument("campaign", help="campaign YAML (configs/campaigns/)")
    p.add_argument("--sim", action="store_true", help="simulated plant (free-running, in parallel)")
    p.add_argument("--jobs", type=_integer(1, 1024), default=None, help="simulated runs at a time (default: the CPU count)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: runs/campaigns/NAME)")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue an earlier campaign in DIR (skip finished runs)")
    again.add_argument("--force", action="store_true", help="replace an earlier campaign's files in DIR")
    p.add_argument("--profile", default=None, help="simulated plant profile (overrides the file's plant_profile)")
    p.add_argument("--only", action="append", default=[], metavar="GLOB",
                   help="only the runs whose label matches (repeatable), e.g. '*_step'")
    _view_args(p)

    p = sub.add_parser("watch", help="the live page of a run file or a directory of runs (running or finished), read-only")
    p.add_argument("target", metavar="RUN.h5|DIR")
    _view_args(p, flag=False)

    p = sub.add_parser("stop", help="the ordered safe stop (ramp to 0 V) of a run, campaign or sweep, from any terminal")
    p.add_argument("target", nargs="?", default=None, metavar="RUN.h5|DIR",
                   help="its run file or directory (default: the one run of yours that is running here)")

    p = sub.add_parser("rig", help="the lab rig: `rig check` compares it with the rig file")
    rig_sub = p.add_subparsers(dest="rig_command", required=True, metavar="RIGCOMMAND")
    q = rig_sub.add_parser("check", help="devices, channels, Kepco, loopback, and the paced loop at 0 V")
    q.add_argument("--rig", default="lab", help="rig file: shipped name or path (default: lab)")
    q.add_argument("--backend", default="nidaq", help="backend plugin (default: nidaq)")
    q.add_argument("--loopback", nargs="?", const="ai4", default=None, metavar="AI",
                   help="also drive the AO and read it back on this spare input, wired to it (default ai4)")
    q.add_argument("--seconds", type=_finite, default=10.0, metavar="S", help="paced loop at 0 V for S seconds")
    q.add_argument("--rate", type=_finite, default=10_000.0, metavar="HZ", help="loop rate (default 10000)")
    return ap


#: where a live page listens unless --view-host says otherwise (this machine only)
VIEW_HOST = "127.0.0.1"


def _view_args(p: argparse.ArgumentParser, *, flag: bool = True) -> None:
    """--view (a live page in the browser, docs/view.md) and where it listens."""
    if flag:
        p.add_argument("--view", action="store_true", help="serve a live page of the run (prints its URL, with a token)")
    p.add_argument("--view-host", default=None, metavar="HOST",
                   help="address of the page (default 127.0.0.1, this machine only; another one warns)")
    p.add_argument("--view-port", type=int, default=None, metavar="PORT",
                   help="port of the page (default 8750 or the next free one; 0: any)")


def _view(args: argparse.Namespace):
    from .view import ViewOptions

    if not args.view:  # where a page would listen, with no page: the flag has no effect
        given = [f for f, v in (("--view-host", args.view_host), ("--view-port", args.view_port)) if v is not None]
        if given:
            raise UsageError(f"{' and '.join(given)} without --view: no page is served (add --view, or drop it)")
        return None
    return ViewOptions(host=args.view_host or VIEW_HOST, port=args.view_port)


def _identify_parser(sub) -> None:
    """``ieap-rt identify youngs|freeosc|relax|sweep|fit`` (ieap_rt.identify)."""
    ident = sub.add_parser("identify", help="from bench measurements to a material file (paper section 2.5)")
    isub = ident.add_subparsers(dest="identify_command", required=True, metavar="STEP")
    p = isub.add_parser("youngs", help="Young's modulus from a force-deflection CSV (force_n, deflection_m)")
    p.add_argument("csv")
    p.add_argument("--length-mm", type=_finite, required=True, help="free length l of the strip")
    p.add_argument("--width-mm", type=_finite, required=True, help="width w of the strip")
    p.add_argument("--thickness-um", type=_finite, required=True, help="thickness 2h of the strip")
    p.add_argument("--length-std-mm", type=_finite, default=0.0)
    p.add_argument("--width-std-mm", type=_finite, default=0.0)
    p.add_argument("--thickness-std-um", type=_finite, default=0.0)
    p = isub.add_parser("freeosc", help="natural frequency and damping from a free oscillation (run file or CSV t_s, x_m)")
    p.add_argument("record", help="run file (.h5) or CSV")
    p.add_argument("--start", type=_finite, default=None, metavar="S", help="the free response starts here [s]")
    p.add_argument("--baseline", choices=("auto", "constant", "exponential"), default="auto")
    p = isub.add_parser("relax", help="back-relaxation of a held open-loop voltage step (run file): the observer's "
                                      "back_relaxation_fraction and _tau_s")
    p.add_argument("record", help="run file (.h5) of an open-loop step held for many tau")
    p.add_argument("--material", metavar="MATERIAL", default=None,
                   help="the model G the fit uses (name or file); default: the run's material")
    p = isub.add_parser("sweep", help="frequency responses by open-loop sines (or a multisine)")
    p.add_argument("config", help="experiment YAML with controller {type: open_loop} and a sweep section")
    p.add_argument("--sim", action="store_true", help="the simulated plant instead of the rig")
    p.add_argument("--out", metavar="DIR", default=None, help="directory of the sweep file and its runs")
    p.add_argument("--seed", type=_seed, default=None, help="seed of the simulated noise")
    p.add_argument("--force", action="store_true", help="overwrite an existing sweep file")
    _view_args(p)
    p = isub.add_parser("fit", help="fit d, a0, ke, C-, r2' to a sweep; write a material file and a Bode plot")
    p.add_argument("sweep", help="sweep file (YAML, from identify sweep)")
    p.add_argument("--material", metavar="START.yaml", default=None, help="start values and measured values")
    p.add_argument("--out", metavar="FITTED.yaml", required=True)
    p.add_argument("--plot", metavar="FILE.png", default=None, help="default: FITTED.png")
    p.add_argument("--free-oscillation", metavar="RECORD", default=None, help="take f0 and xi from this record")
    p.add_argument("--curve", metavar="AMPLITUDE_SWEEP", default=None,
                   help="an amplitude sweep (sweep: {amplitudes_v: [...]}): fit the actuator's static input curve "
                        "from it and the linear model to SWEEP corrected by it")
    p.add_argument("--starts", type=_integer(1, 100), default=6, help="Nelder-Mead starts (the start material and draws around it)")
    p.add_argument("--max-evaluations", type=_integer(1, 10_000_000), default=6000, metavar="N", help="per Nelder-Mead round")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the extra starts")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")


def _identify(args: argparse.Namespace) -> int:
    from .identify import command as C

    step = args.identify_command
    if step == "youngs":
        return C.youngs_command(args.csv, length_mm=args.length_mm, width_mm=args.width_mm,
                                thickness_um=args.thickness_um, length_std_mm=args.length_std_mm,
                                width_std_mm=args.width_std_mm, thickness_std_um=args.thickness_std_um)
    if step == "freeosc":
        return C.freeosc_command(args.record, start_s=args.start, baseline=args.baseline)
    if step == "relax":
        return C.relax_command(args.record, material=args.material)
    if step == "sweep":
        from .identify.sweep import sweep_command

        return sweep_command(args.config, sim=args.sim, out_dir=args.out, seed=args.seed, force=args.force,
                             view=_view(args))
    return C.fit_command(args.sweep, out=args.out, material=args.material, plot=args.plot,
                         freeosc=args.free_oscillation, starts=args.starts, seed=args.seed, force=args.force,
                         max_evaluations=args.max_evaluations, curve=args.curve)


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "check":
        from .checkcmd import check

        return check(args.config)
    if args.command == "model":
        from .modelinfo import model_command

        return model_command(args.material, leak_hz=args.leak_hz, plot=args.plot)
    if args.command == "design":
        from .design.command import design_command

        return design_command(args.config, out=args.out, as_json=args.json)
    if args.command == "run":
        from .runner.command import run_command

        return run_command(
            args.config,
            sim=args.sim,
            duration_s=args.duration,
            realtime=args.realtime,
            out_dir=args.out,
            seed=args.seed,
            record=not args.no_record,
            debug=args.debug,
            view=_view(args),
        )
    if args.command == "bench":
        from .rt.bench import bench_command

        return bench_command(args.config, steps=args.steps, as_json=args.json)
    if args.command == "rig":
        from .rigcmd import rig_check_command

        return rig_check_command(args.rig, backend=args.backend, loopback=args.loopback, seconds=args.seconds,
                                 rate_hz=args.rate)
    if args.command == "info":
        from .datalog.info import info_command

        return info_command(args.run)
    if args.command == "identify":
        return _identify(args)
    if args.command == "report":
        from .report.command import report_command

        return report_command(args.runs, out=args.out, as_json=args.json)
    if args.command == "campaign":
        from .campaign.command import campaign_command

        return campaign_command(args.campaign, sim=args.sim, jobs=args.jobs, out=args.out, resume=args.resume,
                                force=args.force, profile=args.profile, only=args.only, view=_view(args))
    if args.command == "watch":
        from .view.command import watch_command

        return watch_command(args.target, host=args.view_host or VIEW_HOST, port=args.view_port)
    if args.command == "stop":
        from .view.command import stop_command

        return stop_command(args.target)
    raise AssertionError(args.command)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    args = build_parser().parse_args(argv)
    if args.debug:  # the loop and writer processes print their tracebacks too
        os.environ.setdefault("IEAP_RT_DEBUG", "1")
    try:
        return _dispatch(args)
    except RunAborted as exc:  # a run stopped (a signal, a fault): the code of its end reason
        from .runner.exitcodes import exit_code_for

        print(f"ieap-rt: stopped: {_one_line(str(exc))}", file=sys.stderr)
        return exit_code_for(exc.reason)
    except IeapError as exc:  # one line whatever a message quotes (a key with a newline, a path)
        print(f"ieap-rt: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ieap-rt: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output went away: the output is lost, say so
        _drop_stdout()
        print("ieap-rt: error: stdout: closed (broken pipe): output lost", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug in ieap-rt: one line, the traceback on request
        if args.debug or os.environ.get("IEAP_RT_DEBUG"):
            import traceback  # only here: with linecache and tokenize ~5 ms of every command

            traceback.print_exc()
        print(f"ieap-rt: internal error: {type(exc).__name__}: {_one_line(str(exc))} (rerun with --debug)", file=sys.stderr)
        return 3


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n").replace("\0", "\\0")


def _drop_stdout() -> None:
    """Point fd 1 at /dev/null, so the interpreter's exit flush does not fail again."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.close(null)
    except OSError:
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

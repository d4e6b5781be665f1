"""The simulated plant: the physical world behind the DAQ's terminals (backend plugin ``sim``).

What the loop writes and reads goes through the same path as on the rig::

    AO volts -> DAC (16 bit, +-10 V) -> Kepco amplifier (gain, +-20 V) -> V
    V -> gain nonlinearity N(V) -> back-relaxation 1 - b/(tau s + 1) -> actuator G'(s) -> joint x
    joint x -> rod's bending mode -> tip -> laser meter (resolution, noise, range, V/m) -> ADC -> raw[0]
    joint x -> sensor H(s) -> current (+ random-walk drift + white noise)
          -> current amplifier (V/A) -> ADC                                       -> raw[1]
    V -> series R + C electrical model -> current monitor -> ADC                  -> raw[2]

G'(s) is the actuation model with a model mismatch (:class:`~ieap_rt.models.Perturbation`, fixed
factors or a seeded draw from an :class:`~ieap_rt.uncertainty.UncertaintySet`); the sensor current is
that of the perturbed motion (``sensor_actuation_ss(material, pert)``). Everything after the static
nonlinearity N is linear and time-invariant and is discretized exactly with a zero-order hold at the
loop rate (the DAC holds its value between samples, and so does N(V)): integrated exactly, not by
Euler steps.

Profiles (``sim: {profile: ...}``) pick a documented set of effects; every key given beside the
profile overrides it (``null``/absent: the profile's value):

=============  ==================================================================================
``ideal``      the design model, exactly: no noise, drift, quantization, limit, mismatch or rig
               effect. Equal to ``scipy.signal.dlsim`` of :meth:`SimBackend.discrete_plant` (the
               exactness tests use it).
``instruments`` the design model behind real instruments: laser noise and resolution, sensor noise
               and drift, 16-bit ADC/DAC, the amplifier's limit. The default (what ``--sim`` did
               before profiles existed).
``rig``        ``instruments`` plus what the design model leaves out, so that a design is tried on
               a plant it was not designed for: a model mismatch drawn from the default uncertainty
               set (seeded by the run's seed, recorded), back-relaxation, the rod's bending mode,
               and for ipmc3 a gain nonlinearity (``RIG``).
=============  ==================================================================================

What each effect stands for (magnitudes in ``RIG``; all *unverified* guesses unless said):

- **mismatch**: the identified model's parameters are not the rig's (the paper's own explanation of
  Table 2 vs Table 3). Fixed factors, or ``draw: true`` for a uniform draw from ``within`` (default:
  the design's robustness set, :data:`~ieap_rt.uncertainty.DEFAULT_SET`).
- **back-relaxation** (``back_relaxation_fraction`` b, ``back_relaxation_tau_s`` tau): under a held
  voltage an IEAP bends, then relaxes back as cations redistribute (the paper's ref. [54]; its #3
  "zero position changes" and the voltage that runs into the 3.5 V limit after 2-11 s while holding
  1 mm). Modelled as the moment p(s) V times 1 - b/(tau s + 1): a held voltage gives a deflection that
  decays from G(0) V to (1 - b) G(0) V with time constant tau; back at 0 V the tip undershoots to
  -b x and creeps back to zero (the moving "zero").
- **gain nonlinearity** (``gain_knee_v`` k): N(V) = k tanh(V / k), unit small-signal gain, a
  deflection that grows less than linearly at large voltage (the paper's "strong nonlinear relation
  between input voltage and output position" of the stiff #3). ``0``: linear. ``gain_knee_shape:
  algebraic``: N(V) = V / sqrt(1 + (V/k)^2) instead, a soft clip of another shape (for checking that
  an identification of the curve does not rely on the tanh family).
- **bending mode** (``bending_mode_residue`` e, ``bending_mode_hz`` f2, ``bending_mode_damping`` z2):
  the carbon-fibre rod is not rigid; the laser sees tip = x (1 - e (s/w2)^2 / ((s/w2)^2 + 2 z2 s/w2
  + 1)), w2 = 2 pi f2: the joint's deflection at DC, (1 - e) of it far above w2, a lightly damped
  peak of about e / (2 z2) near w2, driven by the joint's acceleration. The sensor (at the clamp)
  does not see it. ``e = 0``: rigid.
- **noise, drift, quantization, limit**: the instruments (``DEFAULT_DRIFT``: per material, plausible
  guesses; the paper reports drift qualitatively, strongest for #3).

The actuator's electrical model (``actuator_resistance_ohm``, ``actuator_capacitance_f``) is
*unverified* too; it only feeds the recorded actuator current (driven by V, before N).

Realtime methods: :meth:`read` returns a preallocated list; :meth:`write` is the bound ``send`` of a
generator whose local variables hold the plant's states (no attribute look-ups, no allocation).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ieap_rt.config import FieldError, param, parse, written
from ieap_rt.errors import ConfigError, DriverError
from ieap_rt.models import NOMINAL, Perturbation, sensor_actuation_abcd
from ieap_rt.rt.backend import Backend, BackendSetup
from ieap_rt.rt.kernel import compile_source, linear_expr, sparse_realization, update_lines
from ieap_rt.uncertainty import DEFAULT_SET, FACTOR_MAX, FACTOR_MIN, UncertaintySet

__all__ = ["SimBackend", "SimOptions", "MismatchConfig", "DEFAULT_DRIFT", "PROFILES", "RIG", "resolve"]

#: random-walk intensity of the sensor's bias current [A / sqrt(s)] by material (unverified guesses,
#: ordered as the paper observed: #3 drifts most)
DEFAULT_DRIFT = {"cpc1": 2e-14, "ipmc2": 2e-14, "ipmc3": 2e-13}

_NOISE_BLOCK = 4096


@dataclass(frozen=True, kw_only=True)
class MismatchConfig:
    """The plant's actuation model against the design model: fixed factors or a seeded draw."""

    freq: float = param(1.0, ge=FACTOR_MIN, le=FACTOR_MAX, doc="factor on the resonance wn (q(0) kept)")
    gain: float = param(1.0, ge=FACTOR_MIN, le=FACTOR_MAX, doc="factor on the DC gain G(0)")
    damping: float = param(1.0, ge=FACTOR_MIN, le=FACTOR_MAX, doc="factor on the damping ratio")
    slow_pole: float = param(1.0, ge=FACTOR_MIN, le=FACTOR_MAX, doc="factor on p(s)'s slow pole (p(0) kept)")
    draw: bool = param(False, doc="draw the factors uniformly from `within` instead")
    within: UncertaintySet = param(default_factory=lambda: DEFAULT_SET, doc="the set a draw comes from")
    seed: int | None = param(None, ge=0, doc="seed of the draw; null: the run's seed")

    def validate(self) -> None:
        if self.draw:
            for name in ("freq", "gain", "damping", "slow_pole"):
                if getattr(self, name) != 1.0:
                    raise FieldError(name, "give fixed factors or draw: true, not both")
        else:
            for name in ("within", "seed"):
                if written(self, name):
                    raise FieldError(name, "only a draw (draw: true) uses it: with fixed factors it has no effect")

    def perturbation(self, run_seed: int | None) -> Perturbation:
        """The factors this run's plant has (a draw is reproducible from its seed)."""
        if not self.draw:
            return Perturbation(freq=self.freq, gain=self.gain, damping=self.damping, slow_pole=self.slow_pole)
        seed = self.seed if self.seed is not None else run_seed
        return self.within.draw(np.random.default_rng(seed))


@dataclass(frozen=True, kw_only=True)
class SimOptions:
    """Options of the simulated plant (the experiment's ``sim`` section); null: the profile's value."""

    profile: Literal["ideal", "instruments", "rig"] = param(
        "instruments", doc="documented set of effects (see the module doc); keys below override it"
    )
    laser_noise_m: float | None = param(None, ge=0, le=0.01, unit="m", doc="white noise of the laser reading, rms")
    laser_quantize: bool | None = param(None, doc="round the laser reading to lab.laser_resolution_m")
    sensor_noise_a: float | None = param(None, ge=0, le=1e-3, unit="A", doc="white noise of the sensor current, rms")
    sensor_drift_a_per_sqrt_s: float | None = param(
        None, ge=0, le=1e-3, doc="random-walk bias of the sensor current; null: the profile's (material's) value"
    )
    adc_quantize: bool | None = param(None, doc="16-bit ADC quantization and clipping")
    dac_quantize: bool | None = param(None, doc="16-bit DAC quantization and clipping")
    amplifier_saturation: bool | None = param(None, doc="clip the amplifier at lab.amplifier_limit_v")
    mismatch: MismatchConfig | None = param(None, doc="the plant's model mismatch; {}: none")
    back_relaxation_fraction: float | None = param(
        None, ge=0, lt=1, doc="fraction b of a held deflection that relaxes back (0: off; unverified)"
    )
    back_relaxation_tau_s: float | None = param(None, ge=1e-3, le=1e4, unit="s", doc="time constant of the back-relaxation")
    gain_knee_v: float | None = param(
        None, ge=0, le=1e3, unit="V", doc="N(V) = k tanh(V/k) at the actuator (0: linear, else at least 1 mV; unverified)"
    )
    gain_knee_shape: Literal["tanh", "algebraic"] | None = param(
        None, doc="the knee's shape: tanh: k tanh(V/k); algebraic: V / sqrt(1 + (V/k)^2), another soft clip (a "
                  "plant whose curve is not the tanh family, for checking an identification)"
    )
    bending_mode_residue: float | None = param(
        None, ge=0, lt=1, doc="fraction e of the tip motion in the rod's bending mode (0: rigid; unverified)"
    )
    bending_mode_hz: float | None = param(None, ge=0.1, le=1e5, unit="Hz", doc="the rod's bending mode frequency")
    bending_mode_damping: float | None = param(None, gt=0, lt=1, doc="the rod's bending mode damping ratio")
    actuator_resistance_ohm: float = param(20.0, ge=1e-3, le=1e6, doc="series resistance of the actuators (unverified)")
    actuator_capacitance_f: float = param(5e-3, ge=1e-9, le=100.0, doc="double-layer capacitance (unverified)")
    initial_position_m: float = param(0.0, ge=-1.0, le=1.0, unit="m", doc="tip offset at rest (the laser's zero)")
    plant_material: str | None = param(
        None, doc="the simulated strip's material (a shipped name, or a file relative to the config); null: the run's. "
                  "For planning a run whose `material` is one identified on the rig: the plant stays the strip",
    )

    def validate(self) -> None:
        if self.gain_knee_v is not None and 0 < self.gain_knee_v < 1e-3:
            raise FieldError("gain_knee_v", f"{self.gain_knee_v:g} V: 0 (linear) or at least 1 mV")
        # an effect's parameters, where the effect is off (given 0, or the profile's 0: every material's
        # rig profile has both effects on, the other profiles neither)
        for switch, params in (("back_relaxation_fraction", ("back_relaxation_tau_s",)),
                               ("bending_mode_residue", ("bending_mode_hz", "bending_mode_damping"))):
            value = getattr(self, switch)
            if value == 0 or (value is None and self.profile != "rig"):
                for name in params:
                    if written(self, name) and getattr(self, name) is not None:
                        why = f"{switch} is 0" if value == 0 else f"profile {self.profile!r} has no such effect ({switch} 0)"
                        raise FieldError(name, f"{why}: it has no effect (set {switch}, or remove it)")


@dataclass(frozen=True)
class Effects:
    """The resolved set of effects one plant has (profile, material defaults and overrides applied)."""

    profile: str
    laser_noise_m: float
    laser_quantize: bool
    sensor_noise_a: float
    sensor_drift_a_per_sqrt_s: float
    adc_quantize: bool
    dac_quantize: bool
    amplifier_saturation: bool
    mismatch: Perturbation
    mismatch_drawn: bool
    back_relaxation_fraction: float
    back_relaxation_tau_s: float
    gain_knee_v: float
    gain_knee_shape: str
    bending_mode_residue: float
    bending_mode_hz: float
    bending_mode_damping: float


_OFF: dict[str, Any] = dict(
    laser_noise_m=0.0, laser_quantize=False, sensor_noise_a=0.0, sensor_drift_a_per_sqrt_s=0.0,
    adc_quantize=False, dac_quantize=False, amplifier_saturation=False, mismatch=MismatchConfig(),
    back_relaxation_fraction=0.0, back_relaxation_tau_s=10.0, gain_knee_v=0.0, gain_knee_shape="tanh",
    bending_mode_residue=0.0, bending_mode_hz=120.0, bending_mode_damping=0.02,
)
_INSTRUMENTS: dict[str, Any] = dict(
    _OFF, laser_noise_m=10e-6, laser_quantize=True, sensor_noise_a=5e-14, adc_quantize=True,
    dac_quantize=True, amplifier_saturation=True,
)  # sensor drift: DEFAULT_DRIFT of the material

#: the ``rig`` profile's plant effects by material (``"*"``: any other material). Unverified guesses,
#: chosen (see the README's "rig profile" section for the measured steps) so that today's
#: nominal-optimal designs step on this plant more like the paper's measured Table 2 than its
#: simulated Table 3. Back-relaxation: #3 strongest (its 1 mm hold runs the voltage into 3.5 V after
#: 1.6-11 s in the paper), CPC in ionic liquid weakest (it held 1 mm for 300 s). Rod mode: a ~60 mm
#: carbon-fibre rod on a compliant joint, above every loop's band.
RIG: dict[str, dict] = {
    "*": dict(mismatch=MismatchConfig(freq=0.9, gain=1.2, damping=0.7, slow_pole=0.8),
              back_relaxation_fraction=0.2, back_relaxation_tau_s=10.0, gain_knee_v=0.0,
              bending_mode_residue=0.03, bending_mode_hz=120.0, bending_mode_damping=0.02),
    "cpc1": dict(mismatch=MismatchConfig(freq=0.9, gain=0.8, damping=1.5, slow_pole=1.2),
                 back_relaxation_fraction=0.05, back_relaxation_tau_s=20.0),
    "ipmc2": dict(back_relaxation_fraction=0.2, back_relaxation_tau_s=10.0),
    "ipmc3": dict(back_relaxation_fraction=0.4, back_relaxation_tau_s=10.0, gain_knee_v=3.0),
}

PROFILES = ("ideal", "instruments", "rig")


def resolve(opts: SimOptions, material_name: str, run_seed: int | None) -> Effects:
    """The effects a plant has: the profile's values (per material), then the options that are set."""
    base: dict[str, Any]
    if opts.profile == "ideal":
        base = dict(_OFF)
    else:
        base = dict(_INSTRUMENTS, sensor_drift_a_per_sqrt_s=DEFAULT_DRIFT.get(material_name, 2e-14))
        if opts.profile == "rig":
            base.update(RIG["*"])
            base.update(RIG.get(material_name, {}))
    for f in fields(SimOptions):
        v = getattr(opts, f.name)
        if f.name in base and v is not None:
            base[f.name] = v
    mm = base.pop("mismatch")
    assert isinstance(mm, MismatchConfig)
    return Effects(profile=opts.profile, mismatch=mm.perturbation(run_seed), mismatch_drawn=mm.draw, **base)


def _plant_abcd(material, fx: Effects, opts: SimOptions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous LTI part of the plant (A, B, C, D), inputs [N(V), V] -> outputs [tip_m, i_sensor_a,
    i_act_a].

    States: the joint plant [G'; H G'] (``sensor_actuation_ss``), the back-relaxation lag (when on,
    in series before it), the rod's bending mode (two states, when on) and the electrical model.
    """
    A, B, C, _ = sensor_actuation_abcd(material, fx.mismatch)  # the arrays of sensor_actuation_ss
    D = np.zeros((2, 1))
    if fx.back_relaxation_fraction > 0:
        # input filter 1 - b/(tau s + 1): w' = (v - w)/tau, out = v - b w
        b, tau = fx.back_relaxation_fraction, fx.back_relaxation_tau_s
        n = A.shape[0]
        A2 = np.zeros((n + 1, n + 1))
        A2[:n, :n] = A
        A2[:n, n:] = B * -b
        A2[n, n] = -1.0 / tau
        B = np.vstack([B, [[1.0 / tau]]])
        A, C = A2, np.hstack([C, np.zeros((2, 1))])
    if fx.bending_mode_residue > 0:
        # tip = (1 - e) x + e w, w = (2 z s/w2 + 1)/((s/w2)^2 + 2 z s/w2 + 1) x, states (w, w'/w2)
        e, w2, z = fx.bending_mode_residue, 2 * math.pi * fx.bending_mode_hz, fx.bending_mode_damping
        n = A.shape[0]
        A2 = np.zeros((n + 2, n + 2))
        A2[:n, :n] = A
        A2[n, n + 1] = w2
        A2[n + 1, n] = -w2
        A2[n + 1, n + 1] = -2 * z * w2
        A2[n + 1, :n] = w2 * C[0]
        cx = C[0].copy()
        C = np.hstack([C, np.zeros((2, 2))])
        C[0, :n] = (1 - e) * cx
        C[0, n], C[0, n + 1] = e, 2 * z * e
        A, B = A2, np.vstack([B, np.zeros((2, 1))])
    # electrical model on the terminal voltage V: i = (V - vc)/R, dvc/dt = i/C
    R, Cap = opts.actuator_resistance_ohm, opts.actuator_capacitance_f
    n = A.shape[0]
    A2 = np.zeros((n + 1, n + 1))
    A2[:n, :n] = A
    A2[n, n] = -1.0 / (R * Cap)
    B2 = np.zeros((n + 1, 2))
    B2[:n, 0:1] = B
    B2[n, 1] = 1.0 / (R * Cap)
    C2 = np.zeros((3, n + 1))
    C2[:2, :n] = C
    C2[2, n] = -1.0 / R
    D2 = np.zeros((3, 2))
    D2[:2, 0:1] = D
    D2[2, 1] = 1.0 / R
    return A2, B2, C2, D2


def _plant_material(name: str, source: str | None):
    """Setup: the material of ``sim.plant_material`` (a path relative to the config file)."""
    from ieap_rt.models import load_material

    if ("/" in name or name.endswith((".yaml", ".yml"))) and not Path(name).is_absolute() and source:
        name = str(Path(source).parent / name)
    try:
        return load_material(name)
    except ConfigError as exc:
        raise ConfigError(f"{source + ': ' if source else ''}sim.plant_material: {exc}") from None


class SimBackend(Backend):
    """Simulated IEAP rig: DAQ, amplifier, actuator, laser meter and sensor (see the module doc)."""

    name = "sim"
    hardware_clock = False
    options_schema = SimOptions
    simulated = True

    def __init__(self, setup: BackendSetup, options: SimOptions | dict | None) -> None:
        """Setup: parse the options (a dict is validated against :class:`SimOptions`)."""
        if not isinstance(options, SimOptions):
            options = parse(SimOptions, options or {}, source=setup.source, path="sim")
        super().__init__(setup, options)
        material = setup.material if options.plant_material is None else _plant_material(options.plant_material,
                                                                                          setup.source)
        if material is None:
            raise DriverError("sim backend: no material to simulate (set the experiment's material or sim.plant_material)")
        self.material = material
        self.effects = resolve(options, getattr(self.material, "name", ""), setup.seed)
        self.drift_a_per_sqrt_s = self.effects.sensor_drift_a_per_sqrt_s
        self._raw = [0.0, 0.0, 0.0]
        self._gen: Generator[Any, float, Any] | None = None
        self._factory: Callable[..., Generator[Any, float, Any]] | None = None

    @classmethod
    def check_options(cls, options: Any, source: str | None) -> None:
        """``ieap-rt check``: the file ``plant_material`` names loads."""
        if isinstance(options, SimOptions) and options.plant_material is not None:
            _plant_material(options.plant_material, source)

    # ------------------------------------------------------------------ setup
    def discrete_plant_2(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ZOH-discretized LTI part, inputs [N(V), V] -> [tip_m, i_sensor_a, i_act_a] (setup)."""
        from ieap_rt.design import cache
        from ieap_rt.design.discretize import sample  # scipy.signal.cont2discrete's ZOH, without scipy.signal

        abcd, dt = _plant_abcd(self.material, self.effects, self.options), 1.0 / self.setup.rate_hz

        def zoh() -> tuple[np.ndarray, ...]:
            from scipy.linalg import expm

            return sample(*abcd, dt, "zoh", exp=expm)

        # kept in the design cache: a warm run's loop process imports no scipy.linalg for it (~0.15 s)
        Ad, Bd, Cd, Dd = cache.arrays("zoh", (*abcd, dt), zoh)
        return Ad, Bd, Cd, Dd

    def discrete_plant(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ZOH-discretized plant (A, B, C, D): amplifier output [V] -> [x_m, i_sensor_a, i_act_a].

        Linear only without the gain nonlinearity (N(V) = V): then the two inputs add up.
        """
        if self.effects.gain_knee_v > 0:
            raise DriverError("sim backend: the plant with a gain nonlinearity has no linear discrete form")
        Ad, Bd, Cd, Dd = self.discrete_plant_2()
        return Ad, Bd.sum(axis=1, keepdims=True), Cd, Dd.sum(axis=1, keepdims=True)

    def on_configure(self) -> None:
        """Setup: discretize the plant and compile its per-sample generator."""
        lab = self.setup.lab
        o = self.effects
        knee = o.gain_knee_v
        if knee > 0:
            Ad, Bd, Cd, Dd = self.discrete_plant_2()
        else:
            Ad, Bd, Cd, Dd = self.discrete_plant()
        Ad, Bd, Cd, Dd, _ = sparse_realization(Ad, Bd, Cd, Dd)
        if not all(np.all(np.isfinite(np.asarray(m, float))) for m in (Ad, Bd, Cd, Dd)):
            raise DriverError("sim backend: the simulated plant's discretization is not finite (its sim keys at their "
                              "extremes: electrical model, back-relaxation, bending mode)")
        ins = ["Vn", "V"] if knee > 0 else ["V"]
        n = Ad.shape[0]
        xs = [f"x{i}" for i in range(n)]
        dt = 1.0 / self.setup.rate_hz
        lsb_adc = 2.0 * lab.adc_range_v / 2**lab.adc_bits
        lsb_dac = 2.0 * lab.dac_range_v / 2**lab.dac_bits
        noisy = (o.laser_noise_m > 0) or (o.sensor_noise_a > 0) or (self.drift_a_per_sqrt_s > 0)
        L: list[str] = []
        a = L.append

        def clip(v: str, top: float, bot: float) -> None:
            a(f"        if {v} > {top!r}: {v} = {top!r}")
            a(f"        elif {v} < {bot!r}: {v} = {bot!r}")

        def convert(v: str, top: float, bot: float, lsb: float) -> None:
            """A converter: clipped to its range, then rounded to its step (an infinite input is full scale)."""
            clip(v, top, bot)
            a(f"        {v} = floor({v} * {1.0 / lsb!r} + 0.5) * {lsb!r}")
        a("def _plant(raw, mv, refill, floor, tanh):")
        for x in xs:
            a(f"    {x} = 0.0")
        a("    V = 0.0")
        a("    Vn = 0.0")
        a("    j = 0")
        a("    drift = 0.0")
        a("    while True:")
        a(f"        xm = {linear_expr([(Cd[0, i], xs[i]) for i in range(n)] + [(Dd[0, j], ins[j]) for j in range(len(ins))])}")
        a(f"        isen = {linear_expr([(Cd[1, i], xs[i]) for i in range(n)] + [(Dd[1, j], ins[j]) for j in range(len(ins))])}")
        a(f"        iact = {linear_expr([(Cd[2, i], xs[i]) for i in range(n)] + [(Dd[2, j], ins[j]) for j in range(len(ins))])}")
        a(f"        xm += {self.options.initial_position_m!r}")
        if noisy:
            a(f"        if j >= {_NOISE_BLOCK}:")
            a("            refill()")
            a("            j = 0")
            a(f"        drift += {self.drift_a_per_sqrt_s * math.sqrt(dt)!r} * mv[j + {2 * _NOISE_BLOCK}]")
            a(f"        xm += {o.laser_noise_m!r} * mv[j]")
            a(f"        isen += drift + {o.sensor_noise_a!r} * mv[j + {_NOISE_BLOCK}]")
            a("        j += 1")
        edge = lab.laser_range_m * 1.02  # the meter saturates just beyond its range (before rounding: never inf)
        clip("xm", edge, -edge)
        if o.laser_quantize:
            res = lab.laser_resolution_m
            a(f"        xm = floor(xm * {1.0 / res!r} + 0.5) * {res!r}")
            clip("xm", edge, -edge)
        a(f"        v0 = {lab.laser_offset_v!r} + {lab.laser_v_per_m!r} * xm")
        a(f"        v1 = {lab.sensor_amp_gain_v_per_a!r} * isen")
        a(f"        v2 = {lab.current_monitor_v_per_a!r} * iact")
        if o.adc_quantize:
            top = (2 ** (lab.adc_bits - 1) - 1) * lsb_adc
            bot = -(2 ** (lab.adc_bits - 1)) * lsb_adc
            for v in ("v0", "v1", "v2"):
                convert(v, top, bot, lsb_adc)
        a("        raw[0] = v0")
        a("        raw[1] = v1")
        a("        raw[2] = v2")
        a("        ao = yield")
        if o.dac_quantize:
            top = (2 ** (lab.dac_bits - 1) - 1) * lsb_dac
            bot = -(2 ** (lab.dac_bits - 1)) * lsb_dac
            convert("ao", top, bot, lsb_dac)
        a(f"        V = {lab.amplifier_gain_v_per_v!r} * ao")
        if o.amplifier_saturation:
            lim = lab.amplifier_limit_v
            clip("V", lim, -lim)
        if knee > 0 and o.gain_knee_shape == "algebraic":
            a(f"        Vn = V / (1.0 + V * V * {1.0 / knee**2!r}) ** 0.5")
        elif knee > 0:
            a(f"        Vn = {knee!r} * tanh(V * {1.0 / knee!r})")
        for line in update_lines(xs, [f"n{i}" for i in range(n)], Ad, np.asarray(Bd).reshape(n, len(ins)), ins):
            a(f"        {line}")
        self.source = "\n".join(L) + "\n"
        self._factory = compile_source(self.source, "_plant", {}, "<ieap_rt sim plant>")
        self._noise = np.zeros(3 * _NOISE_BLOCK)
        self._noise_mv = self._noise.data  # a memoryview of the block
        self._rng = np.random.default_rng(self.setup.seed)

    def _refill(self) -> None:
        """Realtime (every 4096 samples): new standard-normal noise into the preallocated block."""
        self._rng.standard_normal(out=self._noise)

    def on_arm(self) -> None:
        """Setup: start the plant at rest with 0 V; ``write`` becomes the generator's ``send``."""
        self._refill()
        assert self._factory is not None  # the lifecycle calls on_arm only after on_configure
        gen = self._factory(self._raw, self._noise_mv, self._refill, math.floor, math.tanh)
        next(gen)
        self._gen = gen
        self.write = gen.send  # type: ignore[method-assign,assignment]

    # ------------------------------------------------------------------ realtime
    def read(self) -> list[float]:
        """Realtime: the preallocated ``[laser_v, sensor_v, i_mon_v]`` of the current sample."""
        return self._raw

    def write(self, ao_v: float) -> None:  # bound per instance to the generator's send by on_arm
        """Realtime: set the AO voltage and advance the plant by one sample."""
        raise NotImplementedError

    # ------------------------------------------------------------------ teardown
    def on_stop(self) -> None:
        """Teardown: 0 V at the amplifier (the simulated world is left at rest input)."""
        if self._gen is not None:
            self._gen.send(0.0)

    def on_close(self) -> None:
        """Teardown: drop the generator."""
        if self._gen is not None:
            self._gen.close()
            self._gen = None

    def plant_effects(self) -> list[str]:
        """Setup: the names of the effects this plant has, for the run file and the terminal."""
        o = self.effects
        return [
            name
            for name, on in (
                ("mismatch", o.mismatch != NOMINAL),
                ("back-relaxation", o.back_relaxation_fraction > 0),
                ("gain nonlinearity", o.gain_knee_v > 0),
                ("bending mode", o.bending_mode_residue > 0),
                ("laser noise", o.laser_noise_m > 0),
                ("laser resolution", o.laser_quantize),
                ("sensor noise", o.sensor_noise_a > 0),
                ("sensor drift", o.sensor_drift_a_per_sqrt_s > 0),
                ("ADC", o.adc_quantize),
                ("DAC", o.dac_quantize),
                ("amplifier limit", o.amplifier_saturation),
            )
            if on
        ]

    def summary(self) -> str:
        """Setup: the plant in a few words for the run's summary line: profile and mismatch."""
        o = self.effects
        mm = "none" if o.mismatch == NOMINAL else ("drawn " if o.mismatch_drawn else "") + o.mismatch.describe()
        return f"plant profile {o.profile}, mismatch {mm}"

    def run_attrs(self) -> dict[str, str | float | int]:
        """Setup: attributes of the run file that say which plant the run had."""
        o = self.effects
        out: dict[str, str | float | int] = {
            "sim_profile": o.profile,
            "sim_effects": ", ".join(self.plant_effects()) or "none",
            "sim_mismatch": o.mismatch.describe(),
            "sim_mismatch_drawn": int(o.mismatch_drawn),
        }
        for name, v in zip(("freq", "gain", "damping", "slow_pole"), o.mismatch.as_tuple()):
            out[f"sim_mismatch_{name}"] = float(v)
        for name in ("back_relaxation_fraction", "back_relaxation_tau_s", "gain_knee_v", "bending_mode_residue",
                     "bending_mode_hz", "bending_mode_damping"):
            out[f"sim_{name}"] = float(getattr(o, name))
        if o.gain_knee_v > 0 and o.gain_knee_shape != "tanh":
            out["sim_gain_knee_shape"] = o.gain_knee_shape
        return out

    def describe(self) -> str:
        """One line: the simulated plant, its profile and what is on."""
        name = getattr(self.material, "name", "?")
        return f"sim ({name}; profile {self.effects.profile}: {', '.join(self.plant_effects()) or 'ideal'})"

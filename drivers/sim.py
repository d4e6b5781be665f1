"""The simulated plant: the physical world behind the DAQ's terminals (backend plugin ``sim``).

What the loop writes and reads goes through the same path as on the rig::

    AO volts -> DAC (16 bit, +-10 V) -> Kepco amplifier (gain, +-20 V) -> actuator G(s) -> tip x
    tip x -> laser meter (resolution, noise, range, V/m) -> ADC            -> raw[0]
    tip x -> sensor H(s) -> current (+ random-walk drift + white noise)
          -> current amplifier (V/A) -> ADC                               -> raw[1]
    actuator voltage -> series R + C electrical model -> current monitor -> ADC -> raw[2]

The continuous plant [G; H G; actuator current] (one proper realization, 8 states) is discretized
exactly with a zero-order hold at the loop rate (the DAC holds its value between samples), so it is
integrated exactly, not by Euler steps. Every effect can be switched off in the config's ``sim``
section; with all of them off the plant is exactly the discrete linear system returned by
:meth:`SimBackend.discrete_plant`, which the tests compare against ``scipy.signal.dlsim``.

Magnitudes of noise and drift are per material (``DEFAULT_DRIFT``); they are plausible guesses,
*unverified*: the paper reports the drift qualitatively (strongest for #3). The actuator's electrical
model (``actuator_resistance_ohm``, ``actuator_capacitance_f``) is *unverified* too; it only feeds the
recorded actuator current.

Realtime methods: :meth:`read` returns a preallocated list; :meth:`write` is the bound ``send`` of a
generator whose local variables hold the plant's states (no attribute look-ups, no allocation).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np
from scipy.signal import cont2discrete

from ieap_rt.config import param, parse
from ieap_rt.models import sensor_actuation_ss
from ieap_rt.rt.backend import Backend, BackendSetup
from ieap_rt.rt.kernel import compile_source, linear_expr, sparse_realization

__all__ = ["SimBackend", "SimOptions", "DEFAULT_DRIFT"]

#: random-walk intensity of the sensor's bias current [A / sqrt(s)] by material (unverified guesses,
#: ordered as the paper observed: #3 drifts most)
DEFAULT_DRIFT = {"cpc1": 2e-14, "ipmc2": 2e-14, "ipmc3": 2e-13}

_NOISE_BLOCK = 4096


@dataclass(frozen=True, kw_only=True)
class SimOptions:
    """Options of the simulated plant (the experiment's ``sim`` section)."""

    laser_noise_m: float = param(10e-6, ge=0, unit="m", doc="white noise of the laser reading, rms")
    laser_quantize: bool = param(True, doc="round the laser reading to lab.laser_resolution_m")
    sensor_noise_a: float = param(5e-14, ge=0, unit="A", doc="white noise of the sensor current, rms")
    sensor_drift_a_per_sqrt_s: float | None = param(
        None, ge=0, doc="random-walk bias of the sensor current; null: the material's default"
    )
    adc_quantize: bool = param(True, doc="16-bit ADC quantization and clipping")
    dac_quantize: bool = param(True, doc="16-bit DAC quantization and clipping")
    amplifier_saturation: bool = param(True, doc="clip the amplifier at lab.amplifier_limit_v")
    actuator_resistance_ohm: float = param(20.0, gt=0, doc="series resistance of the actuators (unverified)")
    actuator_capacitance_f: float = param(5e-3, gt=0, doc="double-layer capacitance (unverified)")
    initial_position_m: float = param(0.0, doc="tip offset at rest (the laser's zero)")


def _plant_ct(material, opts: SimOptions) -> ct.StateSpace:
    """Continuous plant: actuator voltage [V] -> [x_m, i_sensor_a, i_act_a]."""
    P = sensor_actuation_ss(material)
    R, Cap = opts.actuator_resistance_ohm, opts.actuator_capacitance_f
    # electrical model: i = (V - vc)/R, dvc/dt = i/C
    n = P.nstates
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = P.A
    A[n, n] = -1.0 / (R * Cap)
    B = np.vstack([np.asarray(P.B), [[1.0 / (R * Cap)]]])
    C = np.zeros((3, n + 1))
    C[:2, :n] = P.C
    C[2, n] = -1.0 / R
    D = np.array([[0.0], [0.0], [1.0 / R]])
    return ct.ss(A, B, C, D)


class SimBackend(Backend):
    """Simulated IEAP rig: DAQ, amplifier, actuator, laser meter and sensor (see the module doc)."""

    name = "sim"
    hardware_clock = False
    options_schema = SimOptions

    def __init__(self, setup: BackendSetup, options: SimOptions | dict | None) -> None:
        """Setup: parse the options (a dict is validated against :class:`SimOptions`)."""
        if not isinstance(options, SimOptions):
            options = parse(SimOptions, options or {}, source=setup.source, path="sim")
        super().__init__(setup, options)
        drift = options.sensor_drift_a_per_sqrt_s
        if drift is None:
            drift = DEFAULT_DRIFT.get(getattr(setup.material, "name", ""), 2e-14)
        self.drift_a_per_sqrt_s = float(drift)
        self._raw = [0.0, 0.0, 0.0]
        self._gen: Generator[Any, float, Any] | None = None
        self._factory: Callable[..., Generator[Any, float, Any]] | None = None
        self.write = self._not_armed  # type: ignore[method-assign]

    # ------------------------------------------------------------------ setup
    def discrete_plant(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ZOH-discretized plant (A, B, C, D): amplifier output [V] -> [x_m, i_sensor_a, i_act_a]."""
        sys = _plant_ct(self.setup.material, self.options)
        Ad, Bd, Cd, Dd, _ = cont2discrete(
            (np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C), np.asarray(sys.D)),
            1.0 / self.setup.rate_hz,
            method="zoh",
        )
        return Ad, Bd, Cd, Dd

    def configure(self) -> None:
        """Setup: discretize the plant and compile its per-sample generator."""
        lab = self.setup.lab
        o = self.options
        Ad, Bd, Cd, Dd = self.discrete_plant()
        Ad, Bd, Cd, Dd, _ = sparse_realization(Ad, Bd, Cd, Dd)
        n = Ad.shape[0]
        xs = [f"x{i}" for i in range(n)]
        dt = 1.0 / self.setup.rate_hz
        lsb_adc = 2.0 * lab.adc_range_v / 2**lab.adc_bits
        lsb_dac = 2.0 * lab.dac_range_v / 2**lab.dac_bits
        noisy = (o.laser_noise_m > 0) or (o.sensor_noise_a > 0) or (self.drift_a_per_sqrt_s > 0)
        L: list[str] = []
        a = L.append
        a("def _plant(raw, mv, refill, floor):")
        for x in xs:
            a(f"    {x} = 0.0")
        a("    V = 0.0")
        a("    j = 0")
        a("    drift = 0.0")
        a("    while True:")
        a(f"        xm = {linear_expr([(Cd[0, i], xs[i]) for i in range(n)] + [(Dd[0, 0], 'V')])}")
        a(f"        isen = {linear_expr([(Cd[1, i], xs[i]) for i in range(n)] + [(Dd[1, 0], 'V')])}")
        a(f"        iact = {linear_expr([(Cd[2, i], xs[i]) for i in range(n)] + [(Dd[2, 0], 'V')])}")
        a(f"        xm += {o.initial_position_m!r}")
        if noisy:
            a(f"        if j >= {_NOISE_BLOCK}:")
            a("            refill()")
            a("            j = 0")
            a(f"        drift += {self.drift_a_per_sqrt_s * math.sqrt(dt)!r} * mv[j + {2 * _NOISE_BLOCK}]")
            a(f"        xm += {o.laser_noise_m!r} * mv[j]")
            a(f"        isen += drift + {o.sensor_noise_a!r} * mv[j + {_NOISE_BLOCK}]")
            a("        j += 1")
        if o.laser_quantize:
            res = lab.laser_resolution_m
            a(f"        xm = floor(xm * {1.0 / res!r} + 0.5) * {res!r}")
        edge = lab.laser_range_m * 1.02  # the meter saturates just beyond its range
        a(f"        if xm > {edge!r}: xm = {edge!r}")
        a(f"        elif xm < {-edge!r}: xm = {-edge!r}")
        a(f"        v0 = {lab.laser_offset_v!r} + {lab.laser_v_per_m!r} * xm")
        a(f"        v1 = {lab.sensor_amp_gain_v_per_a!r} * isen")
        a(f"        v2 = {lab.current_monitor_v_per_a!r} * iact")
        if o.adc_quantize:
            top = (2 ** (lab.adc_bits - 1) - 1) * lsb_adc
            bot = -(2 ** (lab.adc_bits - 1)) * lsb_adc
            for v in ("v0", "v1", "v2"):
                a(f"        {v} = floor({v} * {1.0 / lsb_adc!r} + 0.5) * {lsb_adc!r}")
                a(f"        if {v} > {top!r}: {v} = {top!r}")
                a(f"        elif {v} < {bot!r}: {v} = {bot!r}")
        a("        raw[0] = v0")
        a("        raw[1] = v1")
        a("        raw[2] = v2")
        a("        ao = yield")
        if o.dac_quantize:
            top = (2 ** (lab.dac_bits - 1) - 1) * lsb_dac
            bot = -(2 ** (lab.dac_bits - 1)) * lsb_dac
            a(f"        ao = floor(ao * {1.0 / lsb_dac!r} + 0.5) * {lsb_dac!r}")
            a(f"        if ao > {top!r}: ao = {top!r}")
            a(f"        elif ao < {bot!r}: ao = {bot!r}")
        a(f"        V = {lab.amplifier_gain_v_per_v!r} * ao")
        if o.amplifier_saturation:
            lim = lab.amplifier_limit_v
            a(f"        if V > {lim!r}: V = {lim!r}")
            a(f"        elif V < {-lim!r}: V = {-lim!r}")
        for i in range(n):
            a(f"        n{i} = {linear_expr([(Ad[i, j], xs[j]) for j in range(n)] + [(Bd[i, 0], 'V')])}")
        for i in range(n):
            a(f"        {xs[i]} = n{i}")
        self.source = "\n".join(L) + "\n"
        self._factory = compile_source(self.source, "_plant", {}, "<ieap_rt sim plant>")
        self._noise = np.zeros(3 * _NOISE_BLOCK)
        self._noise_mv = self._noise.data  # a memoryview of the block
        self._rng = np.random.default_rng(self.setup.seed)

    def _refill(self) -> None:
        """Realtime (every 4096 samples): new standard-normal noise into the preallocated block."""
        self._rng.standard_normal(out=self._noise)

    def arm(self) -> None:
        """Setup: start the plant at rest with 0 V; ``write`` becomes the generator's ``send``."""
        self._refill()
        if self._factory is None:
            raise RuntimeError("sim backend: arm() before configure()")
        gen = self._factory(self._raw, self._noise_mv, self._refill, math.floor)
        next(gen)
        self._gen = gen
        self.write = gen.send  # type: ignore[method-assign,assignment]

    # ------------------------------------------------------------------ realtime
    def read(self) -> list[float]:
        """Realtime: the preallocated ``[laser_v, sensor_v, i_mon_v]`` of the current sample."""
        return self._raw

    def write(self, ao_v: float) -> None:  # replaced per instance by the generator's send at arm()
        """Realtime: set the AO voltage and advance the plant by one sample."""
        raise NotImplementedError

    def _not_armed(self, ao_v: float) -> None:
        from ieap_rt.errors import DriverError

        raise DriverError("sim backend: write() before arm()")

    # ------------------------------------------------------------------ teardown
    def safe_stop(self) -> None:
        """Teardown: 0 V at the amplifier (the simulated world is left at rest input)."""
        if self._gen is not None:
            try:
                self._gen.send(0.0)
            except Exception:  # never raises
                pass

    def close(self) -> None:
        """Teardown: drop the generator."""
        if self._gen is not None:
            self._gen.close()
            self._gen = None
        self.write = self._not_armed  # type: ignore[method-assign]

    def describe(self) -> str:
        """One line: the simulated plant and what is on."""
        o = self.options
        effects = [
            name
            for name, on in (
                ("laser noise", o.laser_noise_m > 0),
                ("laser resolution", o.laser_quantize),
                ("sensor noise", o.sensor_noise_a > 0),
                ("sensor drift", self.drift_a_per_sqrt_s > 0),
                ("ADC", o.adc_quantize),
                ("DAC", o.dac_quantize),
                ("amplifier limit", o.amplifier_saturation),
            )
            if on
        ]
        return f"sim ({getattr(self.setup.material, 'name', '?')}; {', '.join(effects) or 'ideal'})"

"""The test's truth for learning: a perturbed plant under a PI, period after period, as the loop runs it.

The plant (the reduced actuation model with a perturbation, ZOH) and the controller are assembled by
python-control (``control.interconnect``: u = K (r - y) + u_ff) and simulated by
``scipy.signal.dlsim``, one period at a time with the state carried over. Each period's samples go into
a real :class:`~ieap_rt.shm.ring.Ring` as the loop writes them, while the feedforward table (the real
shared :class:`~ieap_rt.shm.fftable.FFTable`) switches bank only where the cycle wraps, as the loop does. Nothing here uses the
code under test's closed loop.
"""

from __future__ import annotations

import control as ct
import numpy as np
from scipy.signal import dlsim

from ieap_rt import materials, models
from ieap_rt.shm import ring as shm_ring
from ieap_rt.shm.fftable import W_ACTIVE, W_NEXT, FFTable

#: 1 kHz: the learning is the same at any rate, and a period of 1 Hz is then 1000 samples (fast to simulate)
DT = 1e-3


def pi_controller(kp: float = 300.0, ki: float = 6000.0) -> ct.StateSpace:
    """A discrete PI (Tustin), input error [m], output volts."""
    return ct.c2d(ct.ss(ct.tf([kp, ki], [1.0, 0.0])), DT, "tustin")


def plant(material: str, pert: models.Perturbation = models.NOMINAL) -> ct.StateSpace:
    m = materials.load(material)
    return ct.c2d(ct.ss(models.perturbed_actuation_tf(m, pert, reduced=True)), DT, "zoh")


def closed_loop(G: ct.StateSpace, K: ct.StateSpace) -> ct.StateSpace:
    """Inputs [r, u_ff] -> outputs [y, u]."""
    G = ct.ss(G, inputs=["u"], outputs=["y"])
    K = ct.ss(K, inputs=["e"], outputs=["ufb"])
    err = ct.summing_junction(["r", "-y"], "e", dt=DT)
    tot = ct.summing_junction(["ufb", "uff"], "u", dt=DT)
    return ct.interconnect([G, K, err, tot], inputs=["r", "uff"], outputs=["y", "u"])


def process_sensitivity(G: ct.StateSpace, K: ct.StateSpace):
    """f [Hz] -> the transfer from u_ff to y at f (python-control's frequency response)."""
    P = ct.feedback(G, K)

    def at(f_hz):
        return np.asarray(P(np.exp(2j * np.pi * np.asarray(f_hz, float) * DT))).ravel()

    return at


class Table(FFTable):
    """The real shared table (an empty head), with what the loop does at a cycle wrap (``wrap``: take a
    publication, as the generated loop's reference stage does) and a record of the publications."""

    def __init__(self, cycle):
        super().__init__([], cycle)
        self.published: list[np.ndarray] = []

    def publish(self, cycle, timeout_s=None):
        ok = super().publish(cycle, timeout_s)
        if ok:
            self.published.append(np.array(cycle, float))
        return ok

    def wrap(self):
        if self.words[W_NEXT] != self.words[W_ACTIVE]:
            self.words[W_ACTIVE] = self.words[W_NEXT]

    def playing(self):
        return self.active_cycle()


class PeriodicRun:
    """The loop of :func:`closed_loop` playing ``r_cycle`` and the table, writing the ring.

    ``u_max_v``: samples where |u| exceeds it are flagged saturated (the response stays linear: what
    the learner sees of a saturated period is its flag). ``noise_m``: white noise on the measured y.
    """

    def __init__(self, sys: ct.StateSpace, r_cycle, ring: shm_ring.Ring, table: Table, *, u_max_v=np.inf,
                 noise_m=0.0, seed=0):
        self.sys = (np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C), np.asarray(sys.D), DT)
        self.x = np.zeros(self.sys[0].shape[0])
        self.r = np.asarray(r_cycle, float)
        self.ring, self.table = ring, table
        self.u_max_v, self.noise_m = u_max_v, noise_m
        self.rng = np.random.default_rng(seed)
        self.k = 0

    def _start(self, learner) -> np.ndarray:
        """A period's start: the table's wrap, the learner's first look, the table the period plays."""
        self.table.wrap()
        if learner is not None:
            learner.poll()
        return self.table.playing().copy()

    def period(self, learner=None, polls: int = 4, saturate: bool = False):
        """One period; the learner polls ``polls`` times within it (as the supervisor every 50 ms)."""
        uff = self._start(learner)
        n = self.r.size
        w = np.stack([self.r, uff], axis=1)
        A, B, C, D, _ = self.sys
        _, y, x = dlsim(self.sys, w, x0=self.x)
        self.x = A @ x[-1] + B @ w[-1]
        ym = y[:, 0] + self.noise_m * self.rng.standard_normal(n)
        u = y[:, 1]
        flags = np.where(np.abs(u) > self.u_max_v, shm_ring.FLAG_SATURATED, 0)
        if saturate:
            flags[n // 2] |= shm_ring.FLAG_SATURATED
        self._write(ym, u, uff, flags, learner, polls)
        return float(np.sqrt(np.mean((self.r - y[:, 0]) ** 2)))

    def _write(self, ym, u, uff, flags, learner, polls: int) -> None:
        """The period's rows into the ring, the learner looking in after each chunk but the last: the loop
        has taken its next table at the wrap before anyone outside can see that the period ended (the next
        period's first poll does)."""
        n = self.r.size
        rows = np.zeros((n, len(shm_ring.CHANNELS)))
        for name, v in (("t_s", (self.k + np.arange(n)) * DT), ("ref_m", self.r), ("ref_raw_m", self.r),
                        ("laser_m", ym), ("fb_m", ym), ("est_m", ym), ("u_v", u), ("u_ff_v", uff),
                        ("flags", flags)):
            rows[:, shm_ring.CH[name]] = v
        cuts = np.linspace(0, n, polls + 1).astype(int)
        for a, b in zip(cuts[:-1], cuts[1:]):
            self.ring.data[(self.k + np.arange(a, b)) % self.ring.capacity] = rows[a:b]
            self.ring.header[shm_ring.H_WRITE] = self.k + b
            if learner is not None and b < n:
                learner.poll()
        self.k += n


class HammersteinRun(PeriodicRun):
    """:class:`PeriodicRun` with a static curve ``curve`` (a function of the volts) between the
    controller's output and the plant, simulated sample by sample (dlsim cannot: the curve is not
    linear). ``G`` and ``K`` are the discrete plant and controller (python-control), u = K (r - y) + u_ff."""

    def __init__(self, G: ct.StateSpace, K: ct.StateSpace, curve, r_cycle, ring: shm_ring.Ring, table: Table, *,
                 noise_m: float = 0.0, seed: int = 0):
        super().__init__(closed_loop(G, K), r_cycle, ring, table, noise_m=noise_m, seed=seed)
        self.g = [np.asarray(m, float) for m in (G.A, G.B, G.C, G.D)]
        self.kk = [np.asarray(m, float) for m in (K.A, K.B, K.C, K.D)]
        self.xg = np.zeros(self.g[0].shape[0])
        self.xk = np.zeros(self.kk[0].shape[0])
        self.curve = curve

    def period(self, learner=None, polls: int = 4, saturate: bool = False):
        uff = self._start(learner)
        n = self.r.size
        (Ag, Bg, Cg, _), (Ak, Bk, Ck, Dk) = self.g, self.kk
        y = np.empty(n)
        u = np.empty(n)
        noise = self.noise_m * self.rng.standard_normal(n)
        for i in range(n):
            y[i] = float(Cg[0] @ self.xg)  # strictly proper (ZOH): no feedthrough
            e = self.r[i] - (y[i] + noise[i])
            u[i] = float(Ck[0] @ self.xk + Dk[0, 0] * e) + uff[i]
            self.xk = Ak @ self.xk + Bk[:, 0] * e
            self.xg = Ag @ self.xg + Bg[:, 0] * self.curve(u[i])
        self._write(y + noise, u, uff, np.zeros(n), learner, polls)
        return float(np.sqrt(np.mean((self.r - y) ** 2)))

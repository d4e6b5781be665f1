"""The feedforward table the loop plays, with a cycle another process can replace between periods.

The loop adds u_ff[k] to its feedback controller's output (before the limiter). Like the reference
(:mod:`ieap_rt.experiments.references`), u_ff is a ``head`` played once, aligned sample for sample
with the reference's head, then a ``cycle`` repeated, aligned with the reference's cycle. The head
is a list of floats (the loop indexes it; setup builds it). The cycle lives in an anonymous shared
memory map created before the run's processes are forked, in two banks, so that a learning process
(:meth:`FFTable.publish`, outside the loop's process) can hand the loop a new cycle while the loop
plays the other one::

    words    WORDS int64 slots: W_NEXT (the bank to play from the next period on, set by publish),
             W_ACTIVE (the bank the loop plays, set by the loop), W_PERIODS (cycles the loop has
             completed), W_PUBLISHED (cycles published so far), W_ANSWERED (periods the publisher
             has answered, while it holds a free-running loop in step; :data:`RELEASED` otherwise)
    banks    2 x n float64: bank 0, then bank 1

Protocol (one publisher, the loop the only reader; x86-64 does not reorder stores with stores):

- ``publish`` waits until the loop has taken the previous publication (``W_NEXT == W_ACTIVE``),
  writes the bank the loop does not play, then stores ``W_NEXT``;
- the loop reads ``W_NEXT`` only when its cycle index wraps to 0; if it differs from its bank it
  plays that bank from this sample on and stores ``W_ACTIVE``. Either way it then stores
  ``W_PERIODS`` (so a publisher knows which period the loop is in).

The bank the loop plays is never written while it plays it: a publication is taken whole, at a
period boundary, or not at all. The loop allocates nothing for it (a memoryview item read).

Lockstep (a free-running loop only, :mod:`ieap_rt.rt.loop`'s pacing stage): a publisher that
:meth:`hold` s the loop answers each period p (a verdict, and its publication if any) by storing
``W_ANSWERED = p + 1`` (:meth:`answered`) *after* the publication's ``W_NEXT``; the loop, about to
start period q >= 2, waits (bounded, beating) until ``W_ANSWERED >= q - 1``: period q - 2 answered,
the one-period latency. So what the loop plays no longer depends on how fast the publisher runs.
:meth:`release` (``W_ANSWERED = RELEASED``) lets the loop run on without waiting again. A paced
loop never waits.
"""

from __future__ import annotations

import mmap
import time
from collections.abc import Sequence

import numpy as np

__all__ = ["FFTable", "W_NEXT", "W_ACTIVE", "W_PERIODS", "W_PUBLISHED", "W_ANSWERED", "RELEASED", "WORDS"]

W_NEXT = 0
W_ACTIVE = 1
W_PERIODS = 2
W_PUBLISHED = 3
W_ANSWERED = 4
#: ``W_ANSWERED`` of a table nobody holds the loop for: more periods than any run has
RELEASED = 2**62
WORDS = 8
_WORD_BYTES = WORDS * 8


class FFTable:
    """The u_ff head (played once) and its cycle in two shared banks (see the module doc).

    Create it in the parent before forking (setup). ``head`` [V] is aligned with the reference's
    head, ``cycle`` [V] with its cycle (the same length). ``cycle`` starts in bank 0.
    """

    def __init__(self, head: Sequence[float], cycle: Sequence[float] | np.ndarray) -> None:
        c = np.asarray(cycle, float).ravel()
        if c.size < 1:
            raise ValueError("a feedforward cycle needs at least one sample")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(np.asarray(head, float)))):
            raise ValueError("a feedforward table holds only finite voltages")
        self.head: list[float] = list(map(float, head))
        self.n = int(c.size)
        self.buf = mmap.mmap(-1, _WORD_BYTES + 2 * self.n * 8)  # anonymous, MAP_SHARED: inherited across fork
        self.words = memoryview(self.buf)[:_WORD_BYTES].cast("q")
        #: the loop reads bank b's sample j as ``banks[b * n + j]`` (a Python float, no array object)
        self.banks = memoryview(self.buf)[_WORD_BYTES:].cast("d")
        self._arr = np.frombuffer(self.buf, dtype=np.float64, count=2 * self.n, offset=_WORD_BYTES).reshape(2, self.n)
        self._arr[0] = c
        self._arr[1] = c
        self.words[W_ANSWERED] = RELEASED

    # ---------------------------------------------------------------- the publisher's side
    def publish(self, cycle: np.ndarray, timeout_s: float | None = None) -> bool:
        """Hand the loop a new cycle [V], played from the next period boundary on (not realtime).

        Waits until the loop has taken the previous publication (at most ``timeout_s``; None: as
        long as it takes), then writes the bank the loop does not play and flips the next word.
        Returns False (and publishes nothing) on a timeout. A cycle of the wrong length or with a
        non-finite value is a ValueError: the loop never sees it.
        """
        c = np.asarray(cycle, float).ravel()
        if c.size != self.n:
            raise ValueError(f"a feedforward cycle of {c.size} samples for a table of {self.n}")
        if not np.all(np.isfinite(c)):
            raise ValueError("a feedforward cycle holds only finite voltages")
        t_end = None if timeout_s is None else time.monotonic() + timeout_s
        while self.words[W_NEXT] != self.words[W_ACTIVE]:
            if t_end is not None and time.monotonic() >= t_end:
                return False
            time.sleep(0.0005)
        target = 1 - int(self.words[W_ACTIVE])
        self._arr[target] = c
        self.words[W_PUBLISHED] = self.words[W_PUBLISHED] + 1
        self.words[W_NEXT] = target  # last: the loop may take it from its next wrap on
        return True

    def hold(self) -> None:
        """Hold a free-running loop in step from now on (setup, before the loop starts): it waits at
        each period boundary for :meth:`answered` (see the module doc)."""
        self.words[W_ANSWERED] = 0

    def answered(self, periods: int) -> None:
        """Periods 0 .. ``periods`` - 1 are answered (their publication, if any, is made)."""
        if self.words[W_ANSWERED] != RELEASED:
            self.words[W_ANSWERED] = int(periods)

    def release(self) -> None:
        """The loop waits no more (learning ended, or failed)."""
        self.words[W_ANSWERED] = RELEASED

    @property
    def held(self) -> bool:
        return self.words[W_ANSWERED] != RELEASED

    def pending(self) -> bool:
        """A publication the loop has not taken yet."""
        return self.words[W_NEXT] != self.words[W_ACTIVE]

    # ---------------------------------------------------------------- readers
    @property
    def active_bank(self) -> int:
        return int(self.words[W_ACTIVE])

    @property
    def periods(self) -> int:
        """Cycles the loop has completed (its cycle index wrapped this many times)."""
        return int(self.words[W_PERIODS])

    def active_cycle(self) -> np.ndarray:
        """A copy of the cycle the loop plays now [V]."""
        return self._arr[self.active_bank].copy()

    def samples(self, n: int) -> np.ndarray:
        """The first ``n`` samples as the loop plays them while no publication comes (bank 0)."""
        head = np.asarray(self.head, float)
        if n <= head.size:
            return head[:n].copy()
        reps = -(-(n - head.size) // self.n)
        return np.concatenate([head, np.tile(self._arr[0], reps)])[:n]

    def close(self) -> None:
        """Release the mapping (after every process is done with it)."""
        self.words.release()
        self.banks.release()
        del self._arr
        try:
            self.buf.close()
        except BufferError:
            pass

"""Synthetic input: a deterministic test signal (``--from sine``)."""

from __future__ import annotations

import math
from typing import Any

from .base import InputSample, InputSource


class SineSource(InputSource):
    """Axes ``amplitude * sin(2 pi f t + phase_i)``, phases 0, 2 pi/3, 4 pi/3.

    A pure function of the run time ``t`` (s), so it is deterministic; ``seq`` counts
    reads; no buttons.

    Parameters
    ----------
    frequency : float
        Hz.
    amplitude : float
        In [0, 1].
    """

    def __init__(self, frequency: float = 0.5, amplitude: float = 0.5):
        if not 0.0 <= amplitude <= 1.0:
            raise ValueError(f"amplitude must be in [0, 1], got {amplitude}")
        self.frequency = float(frequency)
        self.amplitude = float(amplitude)
        self._seq = 0

    def value(self, t: float) -> tuple[float, float, float]:
        w = 2.0 * math.pi * self.frequency * t
        a = self.amplitude
        return (
            a * math.sin(w),
            a * math.sin(w + 2.0 * math.pi / 3.0),
            a * math.sin(w + 4.0 * math.pi / 3.0),
        )

    def read(self, t_run: float) -> InputSample:
        s = InputSample(t=t_run, axes=self.value(t_run), seq=self._seq)
        self._seq += 1
        return s

    def close(self) -> None:
        pass

    def info(self) -> dict[str, Any]:
        return {
            "kind": "sine",
            "name": f"sine:{self.frequency:g}Hz,{self.amplitude:g}",
            "profile": None,
            "counters": {"reads": self._seq},
        }

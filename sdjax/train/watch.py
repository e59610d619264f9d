"""Warnings from a run's own diagnostics while it trains: the pose net in the sideways
basin, the depth scale trapped at the network's floor or ceiling.

Both failures show in the diagnostics the step logs (``sdjax.train.step``) within a few
hundred steps, long before an evaluation would show them, and neither recovers by
itself in the runs measured here (``docs/training.md``). The thresholds sit far from
healthy runs: over 100-step windows after the auto-mask's warm-up, the translation's mean
angle to the optical axis stayed at or below 11 deg in the ten main-job variants on KITTI's
motion of ``docs/world.md`` and reached 46-50 deg in both runs there that fell into the
basin (``data.frames_per_drive=48``, seeds 0 and 1; first above 25 deg at steps 150 and
300); the share of pixels at the depth floor or ceiling is 0 in healthy runs. The pose
check assumes a camera that drives forward, as KITTI's and the synthetic world's do.

A warning is a ``TrainingHealthWarning`` (Python's ``warnings``, so a notebook or a test
can filter or catch it), raised once per kind and run; ``health`` reads the same
warnings from a finished run's ``metrics.jsonl`` rows (the main job's report lists them).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable

import numpy as np

__all__ = ["TrainingHealthWarning", "Watch", "health"]

#: Steps a check averages over (a single logged step is noisy; the basin lasts hundreds).
WINDOW = 100
#: Mean angle (degrees) between the predicted translation and the optical axis above which
#: the pose net is taken to be in the sideways basin (a forward-driving camera: near 0).
AXIS_DEG = 25.0
#: Mean share of pixels at the depth network's floor (or ceiling) above which the depth
#: scale is taken to be trapped there.
AT_BOUND = 0.5


class TrainingHealthWarning(UserWarning):
    """A training diagnostic shows a known failure (``sdjax.train.watch``)."""


class Watch:
    """Checks each logged row of a run against the failures above; ``update`` returns the
    warnings not yet given (and raises them as ``TrainingHealthWarning`` with ``emit``).

    ``after``: checks start once a whole window lies past this step (the loop passes the
    auto-mask's warm-up, during which the pose is expected to wander).
    """

    def __init__(self, *, after: int = 0, window: int = WINDOW, axis_deg: float = AXIS_DEG,
                 at_bound: float = AT_BOUND):
        self.after, self.window, self.axis_deg, self.at_bound = int(after), int(window), axis_deg, at_bound
        self.rows: list[dict] = []
        self.given: set[str] = set()

    def update(self, row: dict, *, emit: bool = False) -> list[str]:
        """Adds one logged row (``step`` and the diagnostics); the new warnings' messages."""
        step = int(row["step"])
        self.rows = [r for r in self.rows if r["step"] > step - self.window] + [row]
        if step < self.after + self.window:
            return []
        new = {}
        for kind, message in self._check(step).items():
            if kind not in self.given:
                self.given.add(kind)
                new[kind] = message
        if emit:
            for message in new.values():
                warnings.warn(message, TrainingHealthWarning, stacklevel=2)
        return list(new.values())

    def _mean(self, key: str) -> float | None:
        values = [float(r[key]) for r in self.rows if key in r and np.isfinite(r[key])]
        return float(np.mean(values)) if len(values) >= 3 else None

    def _check(self, step: int) -> dict[str, str]:
        span = f"steps {self.rows[0]['step']}-{step}"
        out = {}
        axis = self._mean("pose_axis_angle")
        if axis is not None and axis > self.axis_deg:
            out["sideways"] = (
                f"{span}: the predicted translation is {axis:.1f} deg off the optical axis on average (above "
                f"{self.axis_deg:g}; a camera driving forward stays near 0): the pose net is in the sideways basin, "
                "where sideways travel explains the flow instead of the forward motion. Runs that fell into it "
                "ended with depth and pose far worse than healthy runs (docs/training.md: the training diagnostics).")
        for key, where in (("depth_floor", "nearest output (its floor)"),
                           ("depth_ceiling", "farthest output (its ceiling)")):
            share = self._mean(key)
            if share is not None and share > self.at_bound:
                out[key] = (f"{span}: {100 * share:.0f} % of the pixels are at the depth network's {where} on "
                            f"average (above {100 * self.at_bound:g} %): the depth scale is trapped there "
                            "(docs/training.md: the training diagnostics).")
        return out


def health(rows: Iterable[dict], *, after: int = 0, **thresholds) -> list[str]:
    """Every warning a ``Watch`` gives over a run's logged rows (``metrics.jsonl``, in step
    order), in the order they arose."""
    watch = Watch(after=after, **thresholds)
    out = []
    for row in rows:
        out += watch.update(row)
    return out

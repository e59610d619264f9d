"""sdjax.train.watch: warnings from the logged diagnostics (the sideways basin, a depth
scale at the network's floor or ceiling), given once, only after the warm-up's window;
and the loop raises them while it trains."""

import numpy as np
import pytest

from sdjax.train import TrainingHealthWarning, health, loop, train
from sdjax.train.watch import Watch
from tests.train.tiny import TINY


def _rows(axis, *, steps=1200, every=10, floor=0.0, ceiling=0.0, seed=0):
    """Logged rows with a translation angle ``axis(step)`` (degrees) plus noise."""
    rng = np.random.default_rng(seed)
    return [{"step": s, "pose_axis_angle": abs(axis(s) + rng.normal(0, 3)), "depth_floor": floor,
             "depth_ceiling": ceiling, "loss": 0.1} for s in range(every, steps + 1, every)]


def test_a_healthy_run_gives_no_warning():
    # Like the healthy runs of docs/world.md: wandering during the warm-up, then single
    # logged spikes up to 25 deg but a mean of a few degrees.
    rows = _rows(lambda s: 30.0 if s <= 50 else (25.0 if s % 200 == 0 else 5.0))
    assert health(rows, after=50) == []


def test_the_sideways_basin_is_named_once_with_its_steps():
    rows = _rows(lambda s: 5.0 if s <= 300 else 45.0)
    warned = health(rows, after=50)
    assert len(warned) == 1  # once, though the basin lasts to the end
    assert "sideways basin" in warned[0] and "off the optical axis" in warned[0]
    # The first window whose mean passes 25 deg ends near step 360 (six of its ten rows at 45).
    span = warned[0].split(":")[0]
    start, end = (int(x) for x in span.removeprefix("steps ").split("-"))
    assert 340 <= end <= 380 and start == end - 90, warned[0]


def test_no_check_before_a_whole_window_past_the_warm_up():
    rows = _rows(lambda s: 60.0)
    watch = Watch(after=50, window=100)
    given = {r["step"]: watch.update(r) for r in rows}
    assert all(not w for s, w in given.items() if s < 150)
    assert given[150] and "sideways basin" in given[150][0]


@pytest.mark.parametrize("key, where", [("floor", "nearest output (its floor)"),
                                        ("ceiling", "farthest output (its ceiling)")])
def test_a_depth_scale_at_the_floor_or_ceiling_is_named(key, where):
    warned = health(_rows(lambda s: 2.0, **{key: 0.8}))
    assert len(warned) == 1 and f"80 % of the pixels are at the depth network's {where}" in warned[0]
    assert health(_rows(lambda s: 2.0, **{key: 0.3})) == []  # sky at the ceiling is not a trapped scale


def test_emit_raises_a_training_health_warning():
    watch = Watch(window=20)
    with pytest.warns(TrainingHealthWarning, match="sideways basin"):
        for r in _rows(lambda s: 60.0, steps=40, every=5):
            watch.update(r, emit=True)


def test_the_loop_warns_while_it_trains(tmp_path, monkeypatch):
    # TINY's 12 steps are no window of 100 after a 50-step warm-up: a watch that flags any
    # angle over 4-step windows stands in, so the warning's path through the loop runs.
    monkeypatch.setattr(loop, "Watch", lambda **kw: Watch(window=4, axis_deg=-1.0))
    with pytest.warns(TrainingHealthWarning, match=r"steps 1-4: the predicted translation is [\d.]+ deg off"):
        train(TINY, tmp_path / "run", show_progress=False)

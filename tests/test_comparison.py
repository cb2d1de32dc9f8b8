"""Comparison plumbing: trial specs, aggregation, the markdown tables, and the Ray task path
(driven through a stand-in `ray` module: a real local Ray instance does not start in this sandbox,
see README)."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from carexplore.app import comparison
from carexplore.errors import UserError


def _summary(method, seed, length, us=None):
    return {
        "method": method, "seed": seed, "status": "completed", "path_length_m": length,
        "sim_time_s": 10.0 * seed, "explored_fraction": 0.5, "collisions": 0, "wall_time_s": 1.0,
        "mi_us_per_beam": {} if us is None else {method: us},
        "mi_us_per_location": {} if us is None else {method: 50 * us},
    }


def test_trial_specs_use_the_same_seeds_for_every_method(tmp_path):
    specs = comparison.trial_specs("lab", ["approx-fsmi", "frontier"], 3, 10, str(tmp_path))
    assert [(s.method, s.seed) for s in specs] == [
        ("approx-fsmi", 10), ("approx-fsmi", 11), ("approx-fsmi", 12),
        ("frontier", 10), ("frontier", 11), ("frontier", 12),
    ]
    with pytest.raises(UserError, match="--trials"):
        comparison.trial_specs("lab", ["fsmi"], 0, 0, str(tmp_path))


def test_aggregate_mean_and_sample_std():
    runs = [_summary("fsmi", 0, 10.0, 1.0), _summary("fsmi", 1, 14.0, 3.0),
            _summary("frontier", 0, 20.0), _summary("frontier", 1, 20.0)]
    doc = comparison.aggregate(runs, ["fsmi", "frontier"])
    f = doc["methods"]["fsmi"]
    assert f["path_length_m"] == {"mean": 12.0, "std": pytest.approx(np.std([10, 14], ddof=1))}
    assert f["mi_us_per_beam"]["mean"] == 2.0
    assert doc["methods"]["frontier"]["path_length_m"] == {"mean": 20.0, "std": 0.0}
    assert np.isnan(doc["methods"]["frontier"]["mi_us_per_beam"]["mean"])
    md = comparison.markdown(doc, "lab")
    assert "| fsmi | 2 | 12.00 ± 2.83 |" in md
    assert "- fsmi: 40.0% shorter" in md  # 1 - 12/20


def test_ray_path_submits_every_trial_and_collects_results(monkeypatch):
    calls = {}

    class _Ref:
        def __init__(self, value):
            self.value = value

    def remote(fn):
        return types.SimpleNamespace(remote=lambda spec: _Ref(fn(spec)))

    fake = types.SimpleNamespace(
        init=lambda **kw: calls.setdefault("init", kw),
        remote=remote,
        wait=lambda pending, num_returns: (pending[:num_returns], pending[num_returns:]),
        get=lambda ref: ref.value,
        shutdown=lambda: calls.setdefault("shutdown", True),
    )
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setattr(comparison, "run_trial", lambda spec: _summary(spec.method, spec.seed, 1.0))
    specs = comparison.trial_specs("lab", ["fsmi", "frontier"], 2, 0, "unused")
    seen = []
    out = comparison._run_on_ray(specs, "auto", seen.append)
    expected = sorted((s.method, s.seed) for s in specs)
    assert sorted((s["method"], s["seed"]) for s in out) == expected
    assert len(seen) == 4 and calls["init"]["address"] == "auto" and calls["shutdown"]


def test_missing_ray_is_a_user_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(UserError, match="--extra cluster"):
        comparison._run_on_ray([], "auto", None)

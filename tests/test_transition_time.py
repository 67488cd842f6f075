"""The onset fits of validation/transition_time.py, on synthetic onset times."""

import importlib.util
import math
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "transition_time", Path(__file__).resolve().parents[1] / "validation" / "transition_time.py")
TT = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(TT)


def _runs(onset, deltas=(1.5625e-6, 6.25e-6, 2.5e-5, 1e-4, 4e-4, 1.6e-3), seeds=3):
    return [{"mu": 0.3, "N": 1000, "delta": d,
             "onsets": {"F3": onset(d) * (1 + 0.01 * k), "cold0.5": onset(d)}}
            for d in deltas for k in range(seeds)]


def test_an_onset_of_c_over_delta_plus_a_fixed_relaxation_is_told_apart_by_the_halves():
    fits = TT.onset_fits(_runs(lambda d: 2.0 / d + 1000.0), {(0.3, 1000): 1.2})
    by = {(f["level"], f["deltas"]): f for f in fits}
    assert set(by) == {(lv, part) for lv in ("F3", "cold0.5")
                       for part in ("all", "<= 0.0001", ">= 0.0001")}
    small, large = by["cold0.5", "<= 0.0001"], by["cold0.5", ">= 0.0001"]
    assert small["exponent"] == pytest.approx(1.0, abs=0.02)  # the relaxation negligible
    assert large["exponent"] < 0.85  # 2 / delta = 1250 ... 2e4 against 1000
    assert small["range"] == [1.5625e-6, 1e-4] and large["range"] == [1e-4, 1.6e-3]


def test_a_level_the_gas_reaches_is_not_fitted_and_late_runs_are_counted():
    runs = _runs(lambda d: 2.0 / d if d > 2e-6 else math.nan, deltas=(1.5625e-6, 1e-4, 4e-4,
                                                                      1.6e-3))
    fits = TT.onset_fits(runs, {(0.3, 1000): 3.5})  # the gas reaches F = 3.5 itself
    assert {f["level"] for f in fits} == {"cold0.5"}
    (fit,) = fits  # four deltas: no halves
    assert fit["deltas"] == "all" and fit["exponent"] == pytest.approx(1.0, abs=1e-6)
    assert fit["not_reached"] == 3 and fit["not_reached_delta"] == [1.5625e-6]

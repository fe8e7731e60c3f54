"""scripts/bench_stats.py: the goal ratio, its spread over resampled rounds, the share of
periods over the goal, the sign test; checked on synthetic rounds whose answers are known
(scaling, symmetry, closed-form binomial tails, scipy's exact test); bench_loop's --report of a
kept run and its plot."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest
from scipy.stats import binomtest

from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
from bench_stats import bootstrap_ratio, noisy_rounds, pooled_ratio, ratio, share_over, sign_test_p  # noqa: E402


def _rounds(seed: int, n: int = 8, size: int = 2000, noisy: tuple[int, ...] = ()) -> list[np.ndarray]:
    """Quiet rounds (errors ~0.05 µs) and noisy ones (3 % of periods hit by 5-300 µs)."""
    rng = np.random.default_rng(seed)
    out = []
    for r in range(n):
        e = rng.exponential(0.05, size)
        if r in noisy:
            hit = rng.random(size) < 0.03
            e[hit] = rng.uniform(5, 300, hit.sum())
        out.append(e)
    return out


def test_ratio_is_against_the_better_floor_and_never_below_one_microsecond():
    assert ratio(10.0, 4.0, 5.0) == 2.5
    assert ratio(0.5, 0.2, 0.03) == 0.5  # both floors under 1 µs: against 1 µs
    assert ratio(3.0, 80.0, 2.0) == 1.5


def test_a_controller_twice_as_bad_in_every_round_is_exactly_twice_pooled_and_in_every_resample():
    floor = [2.0 + e for e in _rounds(1, noisy=(2, 5))]  # every floor p99 above the 1 µs floor
    ctrl = [2.0 * e for e in floor]
    assert math.isclose(pooled_ratio(ctrl, [floor]), 2.0)
    s = bootstrap_ratio(ctrl, [floor], resamples=200)
    assert math.isclose(s.p2_5, 2.0) and math.isclose(s.p97_5, 2.0)


def test_resampling_is_paired_by_round():
    # the controller equal to the floor round by round: any resampling of the same rounds gives 1;
    # drawing the loops' rounds independently would not
    floor = [1.0 + e for e in _rounds(2, noisy=(0, 3, 4))]
    s = bootstrap_ratio([e.copy() for e in floor], [floor], resamples=300)
    assert s.p2_5 == s.p97_5 == 1.0


def test_noise_in_different_rounds_of_equal_loops_gives_one_pooled_and_a_spread_either_side():
    # the floor's rounds are the controller's, swapped in pairs: the noise falls on the controller
    # in even rounds and on the floor in odd ones; pooled, both are the same multiset of errors
    # (ratio 1 exactly), but resampled rounds can hold more of either: the interval straddles the goal
    noisy, quiet = _rounds(3, n=12, noisy=tuple(range(12))), _rounds(4, n=12)
    ctrl = [noisy[r] if r % 2 == 0 else quiet[r] for r in range(12)]
    floor = [ctrl[r ^ 1] for r in range(12)]
    assert math.isclose(pooled_ratio(ctrl, [floor]), 1.0)
    s = bootstrap_ratio(ctrl, [floor], resamples=500, seed=7)
    assert s.p2_5 < 1.0 < 1.25 < s.p97_5
    nr = noisy_rounds([float(np.percentile(e, 99)) for e in ctrl], [[float(np.percentile(e, 99)) for e in floor]])
    assert (nr.controller_only, nr.floor_only, nr.both) == (6, 6, 0) and nr.sign_test_p == 1.0


def test_share_over_counts_strictly_greater_errors():
    assert share_over([np.array([0.5, 1.3]), np.array([2.0, 1.25])]) == 0.5
    assert share_over([np.array([0.5, 1.3])], threshold_us=0.4) == 1.0
    assert math.isnan(share_over([]))


@pytest.mark.parametrize("a,b", [(0, 0), (5, 0), (3, 3), (8, 1), (2, 7), (0, 12), (10, 4)])
def test_sign_test_matches_the_exact_binomial_test(a, b):
    want = 1.0 if a + b == 0 else binomtest(a, a + b, 0.5).pvalue
    assert math.isclose(sign_test_p(a, b), want, rel_tol=1e-12)


def test_sign_test_closed_forms():
    assert math.isclose(sign_test_p(5, 0), 2 / 32)
    assert math.isclose(sign_test_p(8, 1), 2 * (1 + 9) / 512)


def test_noisy_rounds_counts_against_the_better_c_loop_of_each_round():
    ctrl = [0.1, 3.0, 5.0, 0.2, 2.0]
    sleep = [40.0, 30.0, 0.5, 60.0, 50.0]
    spin = [0.05, 0.04, 9.0, 2.0, 1.3]  # round 2: the sleep loop is the better one (0.5)
    nr = noisy_rounds(ctrl, [sleep, spin])
    assert (nr.controller_only, nr.floor_only, nr.both) == (2, 1, 1)  # rounds 1-2; 3; 4


def test_mismatched_rounds_are_refused_by_name():
    with pytest.raises(ValueError, match="bootstrap_ratio.*same number of rounds"):
        bootstrap_ratio(_rounds(5, n=3), [_rounds(6, n=4)])
    with pytest.raises(ValueError, match="noisy_rounds"):
        noisy_rounds([1.0, 2.0], [[1.0]])


def test_the_plot_is_written(tmp_path):
    from bench_loop import _plot

    loops = ["controller", "c_spin"]
    errors = {"controller": _rounds(8, n=3, noisy=(1,)), "c_spin": _rounds(9, n=3)}
    res = {"rounds": 3, "per_round": [{k: {"period_error_p99_us": float(np.percentile(errors[k][r], 99))}
                                       for k in loops} for r in range(3)]}
    out = _plot(errors, loops, res, tmp_path / "bench.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _kept(tmp_path, ctrl_us: float, sleep_us: float, spin_us: float, rounds: int = 2):
    """A --keep directory: bench.json, timing-R.csv, c_sleep-R.txt, c_spin-R.txt; periods off by
    ± the given errors (µs), alternately, so every error is exactly known."""
    T = 1e-3
    sign = np.where(np.arange(500) % 2 == 0, 1.0, -1.0)
    per_round = []
    for r in range(rounds):
        with open(tmp_path / f"timing-{r}.csv", "w") as f:
            f.write("cycle,t_s,period_s,compute_s,sync_send_s\n0,0.0,,1e-4,3e-5\n")  # the first row has no period
            for i, s in enumerate(sign):
                f.write(f"{i + 1},{(i + 1) * T},{float(T + s * ctrl_us * 1e-6)!r},1e-4,3e-5\n")
        for k, us in (("c_sleep", sleep_us), ("c_spin", spin_us)):
            np.savetxt(tmp_path / f"{k}-{r}.txt", T + sign * us * 1e-6, fmt="%.12f")
        per_round.append({"controller": {"period_error_p99_us": ctrl_us}, "c_sleep": {"period_error_p99_us": sleep_us},
                          "c_spin": {"period_error_p99_us": spin_us},
                          "p99_ratio_idle": ctrl_us / max(min(sleep_us, spin_us), 1.0)})
    res = {"rate_hz": 1000.0, "rounds": rounds, "floors": ["idle"], "per_round": per_round, "timing": "sleep_spin",
           "realtime": True, "controller": {"period_error_p99_us": ctrl_us}, "c_sleep": {"period_error_p99_us": sleep_us},  # noqa: E501
           "c_spin": {"period_error_p99_us": spin_us}}
    (tmp_path / "bench.json").write_text(json.dumps(res))
    return tmp_path


def test_a_kept_run_is_reported_again_from_its_raw_files(tmp_path):
    from bench_loop import _report

    work = _kept(tmp_path, ctrl_us=3.0, sleep_us=10.0, spin_us=2.0)
    r = _report(work, str(tmp_path / "again.png"))
    g = r["goal_idle"]
    assert math.isclose(g["p99_ratio_pooled"], 1.5, rel_tol=1e-6)  # 3 µs against the spin loop's 2
    assert math.isclose(g["p99_ratio_spread"]["p2_5"], 1.5, rel_tol=1e-6)
    assert g["rounds_meeting_goal"] == 0 and g["noisy_rounds"]["both"] == 2
    assert r["share_over_goal_us"] == {"controller": 1.0, "c_sleep": 1.0, "c_spin": 1.0}
    assert (tmp_path / "again.png").read_bytes()[:4] == b"\x89PNG"


def test_report_of_a_directory_that_is_not_a_kept_run_names_the_option(tmp_path):
    from bench_loop import _report

    with pytest.raises(SystemExit, match=r"--report .*expected the directory of a finished --keep run"):
        _report(tmp_path, None)
    (tmp_path / "bench.json").write_text('{"rate_hz": 1000.0}')  # not a finished run's summary
    with pytest.raises(SystemExit, match=r"--report .*KeyError"):
        _report(tmp_path, None)
    _kept(tmp_path, 1.0, 1.0, 1.0)
    (tmp_path / "c_spin-1.txt").unlink()
    with pytest.raises(SystemExit, match="c_spin-1.txt"):
        _report(tmp_path, None)


@pytest.mark.parametrize("extra", [["--keep", "x"], ["--rounds", "5"], ["--seconds=9"], ["--control", "cpu=1"],
                                   ["configs/spatial.toml"]])
def test_report_refuses_the_options_of_a_run(tmp_path, extra):
    import subprocess

    p = subprocess.run([sys.executable, str(ROOT / "scripts/bench_loop.py"), "--report", str(tmp_path), *extra],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 1 and "--report DIR runs nothing" in p.stderr

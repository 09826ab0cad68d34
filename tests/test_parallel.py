"""The one parallel runner: results in task order, every task once, the bar's steps counted."""

import pytest

from evaluation.parallel import run_parallel


def square(x):
    return x * x


def steps(n, tick):
    for _ in range(n):
        tick()
    return n


@pytest.mark.parametrize("jobs", [1, 2])
def test_results_come_back_in_task_order_and_each_once(jobs):
    seen = []
    out = run_parallel(square, [3, 1, 2], jobs=jobs, on_result=lambda task, result: seen.append((task, result)))
    assert out == [9, 1, 4] and sorted(seen) == [(1, 1), (2, 4), (3, 9)]
    assert run_parallel(square, [], jobs=jobs) == []


@pytest.mark.parametrize("jobs", [1, 2])
def test_weighted_tasks_tick_from_the_workers(jobs):
    assert run_parallel(steps, [2, 0, 3], jobs=jobs, weight=lambda n: n + 1) == [2, 0, 3]


def test_an_unknown_executor_is_a_usage_error():
    from evaluation.cli import UsageError

    with pytest.raises(UsageError, match="unknown executor"):
        run_parallel(square, [1], executor="slurm")


def test_a_trial_gives_the_same_numbers_every_time():
    """The MPC's BLAS sums run on one thread in a trial: with two, the same trial's metrics moved by
    up to 1.4e-8 from run to run."""
    from evaluation.trials import TrialSpec, run_trial

    spec = TrialSpec(controller="mpc", speed_cmd_mps=0.15, run=0, seed=3, duration_s=2.0, warmup_s=0.5)
    a, b = run_trial(spec), run_trial(spec)
    assert a["error"] is None and not a["failed"]
    numbers = [k for k, v in a.items() if isinstance(v, float) and v == v and "solve" not in k and "time" not in k]
    assert len(numbers) > 10 and max(abs(a[k] - b[k]) for k in numbers) < 1e-10

"""The worker processes that simulate the search's vaults.

Populations and polish starts are spread over forked processes. A Simulator runs in
any thread, but much of a vault's cost (its trajectory columns, the constraints) is
Python, which holds the interpreter's lock: processes scale where threads do not
(benchmarks/bench_sim.py measures both). What `Workers` computes does not depend on
how many there are.

The one process-global of the optimiser lives here: `_JOB`, the job a pool worker
serves, set once by the pool's initializer in each worker process (never in the
process that runs the search, which passes its job explicitly).
"""

from __future__ import annotations

import multiprocessing
import signal

import numpy as np
import threadpoolctl

from mjvault.optimize import direct, polish, problem
from mjvault.optimize.job import Job

_JOB: Job | None = None  # in a pool worker: the job it serves
_VAULTS = None  # in a pool worker: the pool's shared count of polish vaults


def one_blas_thread() -> None:
    """numpy's and scipy's linear algebra on one thread in this process, for good.

    The optimum depends on the last bits of the polish's and the direct method's
    linear algebra, and a multithreaded BLAS sums in an order that depends on its
    thread count, which would make a result depend on the machine's cores.
    """
    threadpoolctl.threadpool_limits(limits=1, user_api="blas")


def _serve(job: Job, vaults) -> None:
    global _JOB, _VAULTS
    _JOB, _VAULTS = job, vaults
    one_blas_thread()
    # Ctrl-C is the search's to handle (it ends the pool); a worker that took it too
    # would print its own traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _evaluate(job: Job, task) -> problem.Evaluation:
    x, tracker, path_samples = task
    return problem.evaluate(job.scenario, problem.to_controls(job, x, tracker=tracker),
                            job.bounds, path_samples=path_samples)


def _evaluate_in_worker(task) -> problem.Evaluation:
    return _evaluate(_JOB, task)


def _count_vaults(n: int) -> None:
    with _VAULTS.get_lock():
        _VAULTS.value += n


def _polish_in_worker(task) -> polish.Polished:
    x0, samples = task
    return polish.polish_start(_JOB, x0, samples, on_vaults=_count_vaults)


def _direct_in_worker(x0) -> direct.Outcome:
    return direct.solve_start(_JOB, x0, on_iteration=_count_vaults)


def _begin_in_worker(task):
    from mjvault.optimize import exact

    x0, threads = task
    return exact.begin_start(_JOB, x0, on_iteration=_count_vaults, threads=threads)


def _finish_in_worker(task) -> direct.Outcome:
    from mjvault.optimize import exact

    begun, threads = task
    return exact.finish_start(_JOB, begun, on_iteration=_count_vaults, threads=threads)


class Workers:
    """`job.settings.workers` processes (none for one: everything runs here)."""

    def __init__(self, job: Job):
        self.job = job
        self.count = 0  # vaults simulated through this object (for progress rates)
        self.pool = None
        problem.prepare(job.scenario)  # before forking, so that workers inherit it
        workers = job.settings.workers
        if workers > 1:
            ctx = multiprocessing.get_context("fork")
            self._vaults = ctx.Value("q", 0)  # polish vaults, counted by the workers
            self.pool = ctx.Pool(workers, initializer=_serve, initargs=(job, self._vaults))

    def evaluate(self, xs, *, tracker: bool = False, path_samples=None) -> list[problem.Evaluation]:
        """Score the points xs (tracker vectors, else node-basis points), in order."""
        tasks = [(np.asarray(x, dtype=float), tracker, path_samples) for x in xs]
        self.count += len(tasks)
        if self.pool is None:
            return [_evaluate(self.job, t) for t in tasks]
        chunk = max(1, len(tasks) // (4 * self.job.settings.workers))
        return self.pool.map(_evaluate_in_worker, tasks, chunksize=chunk)

    def polish(self, starts, samples: int, *, on_vaults=None,
               interval_s: float = 2.0) -> list[polish.Polished]:
        """`polish.polish_start` of each start, one start per worker at a time.

        on_vaults: optional callable(total) told, at least every `interval_s` while the
        polish runs, how many vaults it has simulated so far.
        """
        tasks = [(x, samples) for x in starts]
        if self.pool is None:
            done = [0]

            def count(n):
                done[0] += n
                if on_vaults is not None:
                    on_vaults(done[0])

            out = [polish.polish_start(self.job, x, s, on_vaults=count) for x, s in tasks]
        else:
            with self._vaults.get_lock():
                self._vaults.value = 0
            pending = self.pool.map_async(_polish_in_worker, tasks, chunksize=1)
            while not pending.ready():
                pending.wait(interval_s)
                if on_vaults is not None:
                    on_vaults(self._vaults.value)
            out = pending.get()
        self.count += sum(p.evaluations for p in out)
        return out

    def direct(self, starts, *, on_iterations=None, interval_s: float = 2.0) -> list[direct.Outcome]:
        """`direct.solve_start` of each start, one start per worker at a time.

        With exact derivatives, in two parts: every start's two-phase stages
        (`exact.begin_start`), then the rest (`exact.finish_start`) of the starts
        `exact.dropped` keeps, the workers' cores shared among them (CasADi's threads:
        the answers do not depend on how many).

        on_iterations: optional callable(total) told, at least every `interval_s`, how
        many solver iterations the solves have made so far.
        """
        starts = list(starts)
        done = [0]

        def count(n):
            done[0] += n
            if on_iterations is not None:
                on_iterations(done[0])

        if self.pool is not None:
            with self._vaults.get_lock():
                self._vaults.value = 0
        if self.job.settings.direct_derivatives != "exact":
            if self.pool is None:
                return [direct.solve_start(self.job, x, on_iteration=count) for x in starts]
            return self._map(_direct_in_worker, starts, on_iterations, interval_s)
        from mjvault.optimize import exact

        cores = max(1, self.job.settings.workers)
        threads = max(1, cores // max(1, len(starts)))
        if self.pool is None:
            begun = [exact.begin_start(self.job, x, on_iteration=count, threads=threads)
                     for x in starts]
        else:
            begun = self._map(_begin_in_worker, [(x, threads) for x in starts],
                              on_iterations, interval_s)
        drops = exact.dropped(begun)
        going = [k for k, why in enumerate(drops) if why is None]
        threads = max(1, cores // max(1, len(going)))
        if self.pool is None:
            finished = [exact.finish_start(self.job, begun[k], on_iteration=count,
                                           threads=threads) for k in going]
        else:
            finished = self._map(_finish_in_worker, [(begun[k], threads) for k in going],
                                 on_iterations, interval_s)
        out = [exact.finish_start(self.job, bg, dropped=why) if why is not None else None
               for bg, why in zip(begun, drops)]
        for k, o in zip(going, finished):
            out[k] = o
        return out

    def _map(self, fn, tasks, on_iterations, interval_s):
        """fn of each task on the pool, one task per worker at a time, telling
        on_iterations the shared count at least every interval_s."""
        pending = self.pool.map_async(fn, tasks, chunksize=1)
        while not pending.ready():
            pending.wait(interval_s)
            if on_iterations is not None:
                on_iterations(self._vaults.value)
        return pending.get()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()

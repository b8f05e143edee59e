"""Timing shared by the benchmarks: best of several rounds, robust to other
processes sharing the core (a round disturbed by them only loses)."""
import time


def best_rate(fn, items, rounds=5, min_time=0.15):
    """Best items/s of ``fn`` (which handles ``items`` per call) over ``rounds``;
    each round calls it at least once and for at least ``min_time`` seconds."""
    fn()  # warm-up: caches, lazily built state, GL contexts
    best = 0.0
    for _ in range(rounds):
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            if time.perf_counter() - t0 >= min_time:
                break
        best = max(best, items * n / (time.perf_counter() - t0))
    return best

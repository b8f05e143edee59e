"""Timing shared by the benchmarks: best of several rounds, robust to other
processes sharing the core (a round disturbed by them only loses)."""
import time


def best_rate(fn, items, rounds=5, min_time=0.15):
    """Best items/s of ``fn`` (which handles ``items`` per call) over ``rounds``;
    each round calls it at least once and for at least ``min_time`` seconds."""
    return best_rates([fn], items, rounds, min_time)[0]


def best_rates(fns, items, rounds=5, min_time=0.15):
    """``best_rate`` for several functions with their rounds interleaved, so that a burst
    of load from other processes hits all of them alike (the ratios stay fair)."""
    for fn in fns:
        fn()  # warm-up: caches, lazily built state, GL contexts
    best = [0.0] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            n, t0 = 0, time.perf_counter()
            while True:
                fn()
                n += 1
                if time.perf_counter() - t0 >= min_time:
                    break
            best[i] = max(best[i], items * n / (time.perf_counter() - t0))
    return best

"""`tc-robot bench planner`: planner decision times over a coverage run and V̄ recompute times.

Decision = one next_action() plus the on_arrival() calls of its action (what the daemon waits for
between moves). V̄ = one exact geodesic field over a known grid of 100 x 100 and 300 x 300 cells with
seeded random boxes, the best of --repeat computations: a recompute in a running daemon, whose
allocator already holds the memory. The first 300 x 300 computation of the process, which pays for
that memory too, is printed beside it (`potential_300_first_ms`). Last line one JSON object.
"""

from __future__ import annotations

import json
import statistics
import time

import numpy as np


def add_arguments(parser) -> None:
    parser.add_argument("--world", default="office", help="world for the coverage run (default office)")
    parser.add_argument("--repeat", type=int, default=3, help="V̄ timings: best of this many (default 3)")


def potential_times_ms(size: int, repeat: int, seed: int = 0) -> list[float]:
    from tc_robot.core.potential import geodesic_field

    rng = np.random.default_rng(seed)
    passable = np.ones((size, size), dtype=bool)
    for _ in range(size * size // 150):
        c, r = (int(v) for v in rng.integers(0, size - 4, size=2))
        w, h = (int(v) for v in rng.integers(1, 4, size=2))
        passable[c : c + w, r : r + h] = False
    src = (size // 2, size // 2)
    passable[src] = True
    times = []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        geodesic_field(passable, src, 0.34, (0.0, 0.0))
        times.append(1000 * (time.perf_counter() - t0))
    return times


def run(args) -> int:
    from tc_robot.emulator.ideal import run_ideal
    from tc_robot.world import load_world

    world = load_world(args.world)
    r = run_ideal(world, "tc")
    ms = [1000 * s for s in r.decision_s]
    out = {
        "decision_median_ms": statistics.median(ms),
        "decision_max_ms": max(ms),
        "potential_100_ms": min(potential_times_ms(100, args.repeat)),
    }
    big = potential_times_ms(300, args.repeat)
    out["potential_300_ms"] = min(big)
    out["potential_300_first_ms"] = big[0]
    print(f"world {world.name}: {len(ms)} decisions, coverage {100 * r.report['coverage']:.1f}%")
    print(f"decision median {out['decision_median_ms']:.2f} ms, worst {out['decision_max_ms']:.2f} ms")
    print(
        f"V̄ 100x100 {out['potential_100_ms']:.1f} ms, 300x300 {out['potential_300_ms']:.1f} ms"
        f" (best of {len(big)}; the process's first {big[0]:.1f} ms)"
    )
    print(json.dumps({k: round(v, 3) for k, v in out.items()}))
    return 0

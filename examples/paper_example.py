"""Run the paper's example from the library and print its safety certificate.

    python examples/paper_example.py
"""

from __future__ import annotations

from coavoid.metrics import compute_metrics
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build


def main() -> dict[str, object]:
    setup = build(load_scenario("paper-dual-2dof"))
    result = setup.simulate()
    m = compute_metrics(result)
    print(f"status {m['status']}: closest approach {m['min_distance']:.4f} m at "
          f"t = {m['t_min_distance']:.3f} s (r = {setup.cell.r[0]} m)")
    print(f"converged at t = {m['convergence_time']} s; V from {m['lyapunov_initial']:.1f} "
          f"to {m['lyapunov_final']:.3g}, largest rise {m['lyapunov_max_increase']:.2g}")
    return m


if __name__ == "__main__":
    main()

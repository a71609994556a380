"""Run the paper's example from the library and print its safety certificate.

    python examples/paper_example.py
"""

from __future__ import annotations

import coavoid


def main() -> dict[str, object]:
    setup = coavoid.paper_example()   # the built-in scenario paper-dual-2dof
    m = setup.simulate().metrics()
    print(f"status {m['status']}: closest approach {m['min_distance']:.4f} m at "
          f"t = {m['t_min_distance']:.3f} s (r = {setup.cell.r[0]} m)")
    print(f"converged at t = {m['convergence_time']} s; V from {m['lyapunov_initial']:.1f} "
          f"to {m['lyapunov_final']:.3g}, largest rise {m['lyapunov_max_increase']:.2g}")
    return m


if __name__ == "__main__":
    main()

"""A tiny randomized campaign through the Python API, then its summary.

    python examples/campaign_small.py [OUTDIR]

Eight seeded random swaps of two planar arms under the cooperative law and with no
avoidance, run in this process, stored as Parquet rows in OUTDIR (default: a temporary
folder), summarized with rates and 95 % intervals.  Running it again into the same OUTDIR
resumes: nothing is run twice.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from coavoid.campaign.runner import run_campaign
from coavoid.campaign.spec import loads_campaign
from coavoid.campaign.summary import summarize

SPEC = """
[campaign]
name = "small"
seed = 7
n_scenarios = 8
controllers = ["cooperative", "none"]
duration = 2.0
dt = 0.001

[generator]
n_arms = [2]
links = [2]

[safety]
r = 0.1
R = 0.6

[controller]
kp = 100.0
kv = 1000.0
ka = 0.5
delta = 0.1
mu_eps = 50.0
"""


def main(outdir: Path | None = None) -> dict[str, object]:
    out = outdir or Path(tempfile.mkdtemp(prefix="coavoid-campaign-"))
    spec = loads_campaign(SPEC)
    run = run_campaign(spec, out, serial=True, progress=False, spec_text=SPEC)
    print(f"campaign {spec.name}: {run.new} new runs ({run.done_before} already done) "
          f"in {run.seconds:.1f} s into {out}")
    report = summarize(out)
    summary = json.loads((report.parent / "summary.json").read_text())
    for kind, s in summary["controllers"].items():
        col, conv = s["collision"], s["convergence"]
        print(f"  {kind:<12} {s['rows']} runs: collision rate {col['rate']:.2f} "
              f"(95 % CI {col['ci95'][0]:.2f}-{col['ci95'][1]:.2f}), convergence rate "
              f"{conv['rate']:.2f}")
    print(f"summary: {report}")
    return summary


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else None)

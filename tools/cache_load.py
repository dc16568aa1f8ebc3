"""What the quick cache loader (`robopursuit.compiling.QuickLoadCache`) saves at start-up.

    python tools/cache_load.py [--runs 4] [--world classic]

Each run is a fresh process that imports the loop and plays 20 steps (kernels loaded from
a warm cache), with the loader and with numba's own (``_KNOWN_LOAD`` forced off);
prints each run's CPU seconds and whether numba's set-up imported scipy.linalg.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

PROBE = """
import resource, sys
import robopursuit.compiling as c
if sys.argv[1] == "numba":
    c._KNOWN_LOAD = False
from robopursuit.simulation import Simulation
sim = Simulation.from_world(sys.argv[2])
for _ in range(20):
    sim.step()
ru = resource.getrusage(resource.RUSAGE_SELF)
print(f"{ru.ru_utime + ru.ru_stime:.3f} {'scipy.linalg' in sys.modules}")
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--world", default="classic")
    args = parser.parse_args()
    for _ in range(args.runs):
        for loader in ("quick", "numba"):
            out = subprocess.run([sys.executable, "-c", PROBE, loader, args.world],
                                 capture_output=True, text=True, check=True).stdout.split()
            print(f"{loader:6s} cpu {out[0]} s  scipy.linalg loaded: {out[1]}")


if __name__ == "__main__":
    main()

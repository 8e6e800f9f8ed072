"""Large memories: save, load (time and peak RSS), from_arrays and a large batch.

Builds a synthetic memory of about ``--gb`` GB (random states of dimension 6, m = 1, TD and TI
gains and TI controls), saves it once, then times each operation in a fresh subprocess, so that
every peak RSS (``ru_maxrss``) is that operation's own; the RSS after ``import mbilqr`` and the
inputs is reported beside it and subtracted::

    .venv/bin/python benches/large_memory.py --gb 1.0 --batch 10000000

The table gives the seconds, the peak RSS above the baseline, and that peak over the file size.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

#: Bytes per exemplar of the memory file: states 6, control 1, TD and TI gains 6 + 6 and the
#: TI control 1 (f64), solution id and step (u32).
BYTES_PER_ROW = 8 * (6 + 1 + 6 + 6 + 1) + 8

CHILD = r"""
import json, resource, sys, time
import numpy as np
import mbilqr
from mbilqr import _core

what, path, rows, batch = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])

def arrays(rows):
    rng = np.random.default_rng(0)
    s = rng.uniform(-3.0, 3.0, size=(rows, 6))
    return dict(states=s, controls=rng.normal(size=(rows, 1)), gains=rng.normal(size=(rows, 1, 6)),
                ti_gains=rng.normal(size=(rows, 1, 6)), ti_controls=rng.normal(size=(rows, 1)))

def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

inputs = None
if what in ("from_arrays", "build"):
    inputs = arrays(rows)
elif what == "batch":
    memory = _core.Memory.load(path)
    inputs = np.random.default_rng(1).uniform(-3.0, 3.0, size=(batch, 6))
    controller = memory.controller("C-TD")
elif what == "save":
    memory = _core.Memory.load(path)
base = rss()
t = time.perf_counter()
if what == "build":
    a = inputs
    built = _core.Memory.from_arrays(a.pop("states"), a.pop("controls"), a.pop("gains"), **a)
    built.save(path, True)
elif what == "from_arrays":
    a = inputs
    _core.Memory.from_arrays(a["states"], a["controls"], a["gains"],
                             ti_gains=a["ti_gains"], ti_controls=a["ti_controls"])
elif what == "load":
    _core.Memory.load(path)
elif what == "save":
    memory.save(path + ".copy", True)
elif what == "batch":
    controller.batch(inputs)
took = time.perf_counter() - t
print(json.dumps({"seconds": took, "base": base, "peak": rss()}))
"""


def run(what: str, path: Path, rows: int, batch: int) -> dict[str, float]:
    """The figures of `what` from a fresh interpreter."""
    args = [sys.executable, "-c", CHILD, what, str(path), str(rows), str(batch)]
    done = subprocess.run(args, capture_output=True, text=True, check=True)
    result: dict[str, float] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def main() -> None:
    """Builds the memory, times each operation and prints the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gb", type=float, default=1.0, help="memory file size (GB)")
    parser.add_argument("--batch", type=int, default=10_000_000, help="rows of the batch")
    parser.add_argument("--dir", type=Path, default=None, help="folder for the file")
    args = parser.parse_args()
    rows = int(args.gb * 1e9 / BYTES_PER_ROW)
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        path = Path(tmp) / "large.mbq"
        run("build", path, rows, 0)
        size = path.stat().st_size
        print(f"{rows:,} exemplars, n = 6, m = 1, file {size / 1e9:.3f} GB")
        head = f"{'operation':<24} {'seconds':>8} {'base RSS GB':>12} {'peak - base GB':>15}"
        print(f"{head} {'/ file':>7}")
        for what in ("save", "load", "from_arrays", "batch"):
            r = run(what, path, rows, args.batch)
            extra = r["peak"] - r["base"]
            label = f"batch {args.batch:,} rows" if what == "batch" else what
            print(
                f"{label:<24} {r['seconds']:8.2f} {r['base'] / 1e9:12.3f} {extra / 1e9:15.3f}"
                f" {extra / size:7.2f}"
            )


if __name__ == "__main__":
    main()

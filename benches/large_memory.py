"""Large memories: save, load (time and peak RSS), from_arrays and a large batch.

Builds a synthetic memory of about ``--gb`` GB (random states of dimension 6, m = 1, TD and TI
gains and TI controls), saves it once, then times each operation in a fresh subprocess, so that
every peak RSS (``ru_maxrss``) is that operation's own; the RSS after ``import mbilqr`` and the
inputs is reported beside it and subtracted::

    .venv/bin/python benches/large_memory.py --gb 1.0 --batch 10000000

The table gives the seconds, the peak RSS above the baseline, and that peak over the file size.
``load`` reads the current format, which stores the k-d tree (format version 5); ``load v4``
reads the same memory written in format version 4, which stores the states in exemplar order,
so that the loader builds the tree: the two rows, from one run, are the stored tree's gain.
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

def write_v4(memory, out):
    # `memory` (TI gains and controls, no goal, value terms or Q_uu) in format version 4,
    # field by field: the states in exemplar order, no stored tree.
    import struct, zlib
    meta = memory.meta_json.encode()
    head = b"\x89MBILQR\n" + struct.pack("<II", 4, 0b101)
    head += struct.pack("<4Q", memory.dim, memory.control_dim, len(memory), len(meta))
    parts = [memory.states, memory.controls, memory.gains, memory.ti_gains, memory.ti_controls]
    parts = [np.ascontiguousarray(a, dtype="<f8") for a in parts]
    parts += [np.ascontiguousarray(a, dtype="<u4") for a in (memory.solution_ids, memory.steps)]
    tail = (memory.lower, memory.upper, memory.weights)
    parts += [np.ascontiguousarray(a, dtype="<f8") for a in tail]
    crc = 0
    with open(out, "wb") as f:
        for chunk in [head, *(memoryview(a).cast("B") for a in parts), meta]:
            crc = zlib.crc32(chunk, crc)
            f.write(chunk)
        f.write(struct.pack("<I", crc))

def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

inputs = None
if what in ("from_arrays", "build"):
    inputs = arrays(rows)
elif what == "batch":
    memory = _core.Memory.load(path)
    inputs = np.random.default_rng(1).uniform(-3.0, 3.0, size=(batch, 6))
    controller = memory.controller("C-TD")
elif what in ("save", "write_v4"):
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
elif what == "load_v4":
    _core.Memory.load(path + ".v4")
elif what == "write_v4":
    write_v4(memory, path + ".v4")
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
        run("write_v4", path, rows, 0)
        for what in ("save", "load", "load_v4", "from_arrays", "batch"):
            r = run(what, path, rows, args.batch)
            extra = r["peak"] - r["base"]
            label = f"batch {args.batch:,} rows" if what == "batch" else what.replace("_", " ")
            print(
                f"{label:<24} {r['seconds']:8.2f} {r['base'] / 1e9:12.3f} {extra / 1e9:15.3f}"
                f" {extra / size:7.2f}"
            )


if __name__ == "__main__":
    main()

"""Ctrl-C (SIGINT) stops long Rust work within a second: each test starts a subprocess that
prepares its work, says ``ready``, and starts it; the test interrupts it 0.3 s later and times
the process until it exits, with ``KeyboardInterrupt`` on its stderr and the work unfinished.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.slow,
    pytest.mark.timed,
    pytest.mark.skipif(sys.platform == "win32", reason="SIGINT is a POSIX signal"),
]

WORK = """
import signal, sys, time
import numpy as np
from mbilqr import _core

# Ctrl-C as in a foreground shell, also where the test runs in a background job (which
# starts its children with SIGINT ignored, and Python then installs no handler for it).
signal.signal(signal.SIGINT, signal.default_int_handler)

what, path = sys.argv[1], sys.argv[2]
rng = np.random.default_rng(0)
rows = {rows}
memory = _core.Memory.from_arrays(
    rng.normal(size=(rows, 6)), rng.normal(size=(rows, 1)), rng.normal(size=(rows, 1, 6)),
    ti_gains=rng.normal(size=(rows, 1, 6)),
)
X = rng.normal(size=(3_000_000, 6))
controller = memory.controller("C-TD", 8)
work = {{
    "batch": lambda: controller.batch(X),
    "nearest": lambda: memory.nearest(X, 8),
    "load": lambda: _core.Memory.load(path),
    "from_arrays": lambda: _core.Memory.from_arrays(
        memory.states, memory.controls, memory.gains, ti_gains=memory.ti_gains
    ),
}}[what]
if what == "load":
    memory.save(path)
print("ready", flush=True)
started = time.perf_counter()
try:
    work()
except KeyboardInterrupt:
    print(f"interrupted at {{time.time()!r}}", flush=True)
    raise
print(f"done in {{time.perf_counter() - started:.2f}} s", flush=True)
"""

#: The exemplars of the memory: enough for its load and build to take a few seconds.
ROWS = 3_000_000


@pytest.mark.parametrize("what", ["batch", "nearest", "load", "from_arrays"])
def test_ctrl_c_stops_long_work_within_a_second(tmp_path: Path, what: str) -> None:
    script = WORK.format(rows=ROWS)
    args = [sys.executable, "-c", script, what, str(tmp_path / "m.mbq")]
    with subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as proc:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.3)
        sent = time.time()  # the wall clock, shared with the child
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=30)
        finally:
            proc.kill()
    assert "done" not in out, f"the work ended before the signal ({out.strip()}): make it longer"
    assert "KeyboardInterrupt" in err, err
    # From the signal to the KeyboardInterrupt in the child (not counting the interpreter's
    # teardown of its arrays afterwards, which a loaded machine stretches).
    took = float(out.split("interrupted at ")[1]) - sent
    assert took < 1.0, f"the work took {took:.2f} s to stop"

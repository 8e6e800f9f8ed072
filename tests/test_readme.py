"""The README's first Python example runs as written, and its DARE agrees with scipy."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import scipy.linalg

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_first_readme_example_runs_and_its_dare_is_scipys() -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)
    namespace: dict[str, object] = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    A, B, P = (np.asarray(namespace[name]) for name in ("A", "B", "P"))
    expected = scipy.linalg.solve_discrete_are(A, B, np.eye(2), np.array([[0.1]]))
    np.testing.assert_allclose(P, expected, rtol=1e-9)

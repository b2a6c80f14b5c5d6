"""The README's Python example runs as printed, so it cannot drift from the library."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.DOTALL | re.MULTILINE)


def readme_python_blocks() -> list[str]:
    return PYTHON_BLOCK.findall(README.read_text(encoding="utf-8"))


def test_readme_has_one_python_example() -> None:
    blocks = readme_python_blocks()
    assert len(blocks) == 1, f"expected one python block in README.md, found {len(blocks)}"
    assert "import canopycorr" in blocks[0]


def test_readme_python_example_runs() -> None:
    (code,) = readme_python_blocks()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), {"__name__": "readme_example"})
    printed = out.getvalue()
    assert "% of the scanned outline is off target" in printed, printed
    # the comments in the block quote what it prints: keep them true
    for line in code.splitlines():
        if "# prints " in line:
            assert line.split("# prints ", 1)[1].strip() in printed, (line, printed)

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff not installed")
def test_ruff_is_clean():
    out = subprocess.run(
        ["ruff", "check", "src", "tests", "benchmarks"], cwd=REPO, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_importing_the_package_changes_nothing_process_wide():
    # numpy and scipy add filters of their own at import; facedetail must add none.
    code = (
        "import sys, warnings\n"
        "show = warnings.showwarning\n"
        "import facedetail, facedetail.cli, facedetail.figures, facedetail.report\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
        "assert warnings.showwarning is show, 'showwarning replaced'\n"
        "ours = [f for f in warnings.filters if f[2].__module__.startswith('facedetail')]\n"
        "assert not ours, ours\n"
    )
    out = subprocess.run(["python", "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


#: Longest function body the package allows (a longer one does two things).
MAX_FUNCTION_LINES = 80


def test_no_function_is_longer_than_the_limit():
    import ast

    long = []
    for path in sorted((REPO / "src").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                body = node.body[1:] if ast.get_docstring(node) else node.body
                if not body:
                    continue
                # A nested function (a route of an app factory, say) is measured on its own.
                nested = sum(
                    b.end_lineno - b.lineno + 1
                    for b in body
                    if isinstance(b, ast.FunctionDef | ast.AsyncFunctionDef)
                )
                n = body[-1].end_lineno - body[0].lineno + 1 - nested
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, "\n".join(long)

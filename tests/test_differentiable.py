"""The examples of docs/differentiable.md run, and every derivative in them matches central differences (float64).

The test executes the page's own ```python blocks (not a copy): each starts with ``# example: NAME``;
they run in order in one fresh interpreter (float64 is switched on by the first block), and each
derivative is compared with central finite differences by the page's ``check_derivative``. Running
them compiles every example afresh in float64, so those two tests are ``slow``; the default run checks
that every derivative the page takes is checked.
"""

import os
import re
import subprocess
import sys

import pytest

DOC = os.path.join(os.path.dirname(__file__), "..", "docs", "differentiable.md")
DERIVATIVE_CALLS = ("jax.grad(", "jax.jacobian(", "jax.value_and_grad(", "value_and_grad(")


def _blocks() -> dict[str, str]:
    with open(DOC) as f:
        text = f.read()
    blocks = {}
    for code in re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL):
        m = re.match(r"# example: (\w+)\n", code)
        assert m, f"every python block of {DOC} starts with '# example: NAME':\n{code[:80]}"
        assert m.group(1) not in blocks, f"duplicate example name {m.group(1)}"
        blocks[m.group(1)] = code
    return blocks


def _run(names: list[str], timeout: int) -> str:
    blocks = _blocks()
    script = "\n".join(f"{blocks[n]}\nprint('EXAMPLE OK {n}', flush=True)\n" for n in names)
    env = dict(os.environ, JAX_NUMPY_RANK_PROMOTION="raise", JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=timeout, env=env, check=False,
                       cwd=os.path.dirname(DOC))
    assert r.returncode == 0, f"docs example failed:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    for n in names:
        assert f"EXAMPLE OK {n}" in r.stdout
    return r.stdout


def test_every_derivative_in_the_docs_is_checked():
    blocks = _blocks()
    assert {"setup", "kinematics", "clearance", "potentials", "tuning", "refinement"} <= set(blocks)
    assert "def check_derivative" in blocks["setup"] and "jax_enable_x64" in blocks["setup"]
    for name, code in blocks.items():
        if any(c in code for c in DERIVATIVE_CALLS):
            assert "check_derivative(" in code, f"example {name} takes a derivative without checking it"


@pytest.mark.slow  # a fresh float64 interpreter compiles every example: minutes on a small CPU
def test_gradient_examples_run_and_match_finite_differences():
    _run(["setup", "kinematics", "clearance", "potentials"], timeout=600)


@pytest.mark.slow
def test_all_examples_run_including_tuning_and_refinement():
    out = _run(list(_blocks()), timeout=1200)
    assert "refined: True" in out

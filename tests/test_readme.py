"""The README's library example runs as written."""

import re
from pathlib import Path


def _blocks():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_readme_library_example_runs(capsys):
    blocks = _blocks()
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert "(1024,) (1024, 500, 8)" in out and "return_mean" in out
    # the movement-primitives example (the MJX one is left to tests/test_sim.py: its compiles are slow)
    (primitives,) = [b for b in blocks if "from mpjax.primitives import dmp" in b]
    exec(compile(primitives, "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert "(4096, 101, 4) (4096, 101, 4)" in out and "(4,)" in out
    (search,) = [b for b in blocks if "from mpjax import search" in b]
    exec(compile(search, "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert "(8,) True" in out and "(1,) True" in out and "reached: True True" in out
    (contextual,) = [b for b in blocks if "mpjax.search import contextual, vip" in b]
    exec(compile(contextual, "README.md", "exec"), namespace)
    assert "(2,) (2, 2) 64" in capsys.readouterr().out
    (planning,) = [b for b in blocks if "mpjax.planning" in b]
    exec(compile(planning, "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert "(50, 1, 2) True -0.2" in out
    (grasping,) = [b for b in blocks if "mpjax.grasping" in b]
    exec(compile(grasping, "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert "0.7 True" in out

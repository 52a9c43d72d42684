"""What the gallery's scripts share: their command line, a matplotlib figure, the printed result.

Every script of ``examples/`` runs as ``python examples/NAME.py [--quick] [--out FILE]``: the
default settings take under a minute on a 2-core CPU and write ``examples/figures/NAME.png``
(the picture the README shows); ``--quick`` is the seconds-long form the test suite runs. Its
``main(argv)`` returns the numbers it prints (``name=value`` pairs), which the tests check.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

FIGURES = Path(__file__).resolve().parent / "figures"


def parse(doc: str, name: str, argv: list[str] | None) -> argparse.Namespace:
    """``--quick`` and ``--out`` (default ``examples/figures/NAME.png``)."""
    parser = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a seconds-long run (what the tests run)")
    parser.add_argument("--out", type=Path, default=FIGURES / f"{name}.png", help="the figure's path (PNG)")
    return parser.parse_args(argv)


def figure(ncols: int, width: float = 4.3, height: float = 3.6) -> tuple[Any, Any]:
    """A row of ``ncols`` axes on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(width * ncols, height))
    return fig, axes


def save(fig: Any, out: Path) -> None:
    """Write the PNG (80 dpi keeps the committed pictures small) and free the figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)


def report(result: dict[str, float], out: Path) -> dict[str, float]:
    """Print ``name=value`` pairs and the figure's path; return the numbers."""
    print(" ".join(f"{k}={v:.4g}" for k, v in result.items()), f"figure={out}")
    return result

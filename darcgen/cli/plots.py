"""The figures the case commands write: PNG bytes from matplotlib, imported only when drawn.

Rendering returns bytes, never touches the disk: the commands hand them to the one writer
(:func:`darcgen.emit.output.write_tree`) with their other files.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ..analysis.metrics import Envelope


def png(width: float, height: float, draw: Callable[[Any], None]) -> bytes:
    """A ``width`` x ``height`` inch figure, drawn by ``draw(figure)``, as PNG bytes (no
    pyplot: no global state, no display needed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    draw(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def envelope_png(env: Envelope, title: str, time_unit: str, output_unit: str) -> bytes:
    """The Monte Carlo error envelope: min/max band and median against time."""

    def draw(fig: Any) -> None:
        ax = fig.subplots()
        ax.fill_between(env.time, env.lower, env.upper, alpha=0.3, label="min .. max")
        ax.plot(env.time, env.median, label="median")
        ax.set_xlabel(f"t [{time_unit}]")
        ax.set_ylabel(f"e [{output_unit}]")
        ax.set_title(f"{title}: e over {env.runs} stable runs")
        ax.legend()

    return png(7, 4, draw)


def histograms_png(values: Mapping[str, Sequence[float]], units: Mapping[str, str],
                   title: str) -> bytes:  # fmt: skip
    """One histogram per metric (over the runs that have it), in a grid."""
    names = [k for k, v in values.items() if len(v)]

    def draw(fig: Any) -> None:
        cols = 3
        rows = max(1, -(-len(names) // cols))
        axes = fig.subplots(rows, cols, squeeze=False).ravel()
        for ax, name in zip(axes, names, strict=False):
            ax.hist(values[name], bins=min(30, max(5, len(values[name]) // 3)))
            ax.set_xlabel(f"{name} [{units[name]}]" if units[name] else name)
        for ax in axes[len(names):]:
            ax.set_visible(False)
        fig.suptitle(title)
        fig.tight_layout()

    return png(9, 2.6 * max(1, -(-len(names) // 3)) + 0.6, draw)

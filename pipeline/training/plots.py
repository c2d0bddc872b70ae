"""Pictures of training runs (:func:`plot_history`), for asset metadata."""

from __future__ import annotations

import io
from typing import Any, Sequence

# --------------------------------------------------------------------------- plots

def _axes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 3.2), dpi=100)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def _png(fig, ax, title: str) -> bytes:
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def plot_history(history: Sequence[dict[str, Any]], *, title: str = "") -> bytes:
    """PNG bytes of train / validation loss per epoch (log scale), for asset metadata."""
    fig, ax = _axes()
    epochs = [r["epoch"] + 1 for r in history]
    ax.plot(epochs, [r["train_loss"] for r in history], label="train", marker=".")
    val = [(r["epoch"] + 1, r["val_loss"]) for r in history if r.get("val_loss") is not None]
    if val:
        ax.plot(*zip(*val), label="validation", marker=".")
    drops = [r["epoch"] + 1 for prev, r in zip(history, history[1:]) if r["lr"] != prev["lr"]]
    for d in drops:
        ax.axvline(d - 0.5, color="grey", linestyle=":", linewidth=1)
    positive = [v for r in history for v in (r["train_loss"], r.get("val_loss")) if v is not None and v > 0]
    if positive:
        ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (MSE of normalised targets; corner px for FlowFitNet)")
    if history:
        ax.legend()
    return _png(fig, ax, title)




def plot_flow_history(history: Sequence[dict[str, Any]], *, title: str = "") -> bytes:
    """PNG bytes of SilverFlow's training end-point error against the step (log scale)."""
    fig, ax = _axes()
    points = [(r["step"], r["train_epe"]) for r in history if r.get("train_epe", 0) > 0]
    if points:
        ax.plot(*zip(*points), marker=".", label="train crops")
        ax.set_yscale("log")
        ax.legend()
    ax.set_xlabel("step")
    ax.set_ylabel("end-point error, px")
    return _png(fig, ax, title)

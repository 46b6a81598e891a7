"""PNG figures of a bench and of a stability map (matplotlib, the optional ``plot`` extra).

:func:`have_matplotlib` says whether they can be drawn; without it the tables are still
written and the command says how to get the figures (``pip install 'gmrules[plot]'``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

__all__ = ["have_matplotlib", "stability_png", "work_precision_png"]


def have_matplotlib() -> bool:
    """Whether matplotlib can be imported."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


def work_precision_png(rows: Sequence[dict[str, Any]], cost: str, error: str,
                       path: str | os.PathLike, title: str = "",
                       axes: Sequence[str] = ()) -> str:
    """Log error against log cost, one curve per integrator (and per combination of the
    axes); diverged points as crosses on the top edge.  Returns the path."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    errs = [r[error] for r in rows if _finite(r.get(error))]
    top = max(errs) * 10 if errs else 1.0
    groups: dict[tuple[Any, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r.get("combo"), str(r.get("integrator"))), []).append(r)
    combos = len({k[0] for k in groups})
    for (_combo, integ), group in groups.items():
        ok = sorted((r for r in group if r.get("status") == "ok" and _finite(r.get(error))
                     and _finite(r.get(cost))), key=lambda r: r[cost])
        label = integ if combos == 1 else f"{integ} ({_combo_label(group[0], axes)})"
        line, = ax.plot([r[error] for r in ok], [r[cost] for r in ok], "o-", label=label)
        bad = [r for r in group if r.get("status") == "diverged" and _finite(r.get(cost))]
        if bad:
            ax.plot([top] * len(bad), [r[cost] for r in bad], "x", color=line.get_color(),
                    markersize=9, mew=2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"error ({error}, m)")
    ax.set_ylabel({"step_s_per_sim_s": "wall time per simulated second (s/s)",
                   "evals_per_sim_s": "force evaluations per simulated second"}.get(cost, cost))
    ax.set_title(title + ("  (× diverged)" if any(r.get("status") == "diverged"
                                                   for r in rows) else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _combo_label(row: dict[str, Any], axes: Sequence[str]) -> str:
    return ", ".join(f"{k}={row[k]:g}" for k in axes if k in row) or f"set {row.get('combo')}"


def stability_png(rows: Sequence[dict[str, Any]], critical: Sequence[dict[str, Any]],
                  axis: str, path: str | os.PathLike, title: str = "") -> str:
    """dt against the parameter ``axis``, one panel per integrator: stable runs as dots,
    diverged as crosses, the predicted limit as a line and the observed critical dt as
    squares.  Returns the path."""
    plt = _pyplot()
    integs = list(dict.fromkeys(str(c["integrator"]) for c in critical))
    fig, axes = plt.subplots(1, len(integs), figsize=(4.2 * len(integs), 4.2), squeeze=False,
                             sharey=True)
    for ax, integ in zip(axes[0], integs, strict=True):
        grid = [r for r in rows if r.get("integrator") == integ and r.get("stage") == "grid"]
        for status, marker, color in (("ok", "o", "tab:green"), ("diverged", "x", "tab:red")):
            pts = [r for r in grid if r.get("status") == status]
            ax.plot([r[axis] for r in pts], [r["dt"] for r in pts], marker, color=color,
                    linestyle="none", label="stable" if status == "ok" else "diverged")
        crit = sorted((c for c in critical if c["integrator"] == integ), key=lambda c: c[axis])
        pred = [c for c in crit if _finite(c.get("predicted"))]
        ax.plot([c[axis] for c in pred], [c["predicted"] for c in pred], "-", color="k",
                label="predicted (ω_max)")
        obs = [c for c in crit if _finite(c.get("observed"))]
        ax.plot([c[axis] for c in obs], [c["observed"] for c in obs], "s", mfc="none",
                color="tab:blue", label="observed blow-up")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(axis)
        ax.set_title(integ)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("dt (s)")
    axes[0][0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)

"""Matplotlib figures of a report (Agg backend: no display needed).

Each function draws one figure, saves it as a PNG and returns its path; a
figure that has nothing to show is not drawn (the function returns None).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402
import numpy as np  # noqa: E402

from sphbench.metrics import fit_convergence  # noqa: E402

DPI = 110
WIDTH_IN = 7.0
_LABELS = {"rho": r"$\rho$", "v": r"$v$", "P": r"$P$", "u": r"$u$", "vphi": r"$v_\phi$"}


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def profiles_figure(profiles: dict[str, np.ndarray], title: str, path: Path) -> Path | None:
    """Particle values (dots) against the exact solution (line), per quantity."""
    return code_profiles_figure({"SPH": profiles}, title, path)


def code_profiles_figure(by_code: dict[str, dict[str, np.ndarray]], title: str,
                         path: Path) -> Path | None:
    """Each code's particle values (one colour and marker per code) overlaid
    on the exact solution (line), per quantity the codes share."""
    first = next(iter(by_code.values()))
    axis_name = "x" if "x" in first else "r" if "r" in first else None
    quantities = [k for k in first if f"{k}_exact" in first
                  and all(k in p and axis_name in p for p in by_code.values())]
    if axis_name is None or not quantities:
        return None
    columns = min(2, len(quantities))
    rows = -(-len(quantities) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(WIDTH_IN, 2.3 * rows), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # Distinct markers, so that codes that agree stay visible on each other.
    markers = (".", "x", "+", "1")
    for ax, name in zip(axes.flat, quantities, strict=False):
        for i, (code, profiles) in enumerate(by_code.items()):
            ax.plot(profiles[axis_name], profiles[name], markers[i % len(markers)],
                    ms=3.0, mew=0.6, alpha=0.7, color=colours[i % len(colours)], label=code,
                    rasterized=True)
        coordinate = first[axis_name]
        order = np.argsort(coordinate, kind="stable")
        ax.plot(coordinate[order], first[f"{name}_exact"][order], "-", lw=1.2,
                color="black", label="exact")
        ax.set_xlabel(axis_name)
        ax.set_ylabel(_LABELS.get(name, name))
    for ax in list(axes.flat)[len(quantities):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def time_series_figure(series: dict[str, np.ndarray], title: str, path: Path) -> Path | None:
    """A family's per-step record (e.g. the KH mode amplitude) against time."""
    if "t" not in series or len(series) < 2:
        return None
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 2.4))
    for name, values in series.items():
        if name != "t":
            ax.semilogy(series["t"], np.abs(values), label=name)
    ax.set_xlabel("t")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def convergence_figure(resolutions: np.ndarray, errors: dict[str, np.ndarray],
                       theory: dict[str, float | None], title: str, path: Path) -> Path | None:
    """log-log L1 against dx = 1 / resolution, with the fitted slope and the
    theoretical slope (anchored at the finest resolution)."""
    resolutions = np.asarray(resolutions, dtype=np.float64)
    if resolutions.size < 2 or not errors:
        return None
    spacing = 1.0 / resolutions
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 3.2))
    for index, (metric, values) in enumerate(errors.items()):
        values = np.asarray(values, dtype=np.float64)
        good = np.isfinite(values) & (values > 0)
        if good.sum() < 2:
            continue
        color = f"C{index}"
        fit = fit_convergence(spacing[good], values[good])
        ax.loglog(spacing[good], values[good], "o", color=color, label=f"{metric}")
        ax.loglog(spacing[good], fit.predict(spacing[good]), "-", color=color,
                  label=f"fit, slope {fit.order:.2f}")
        slope = theory.get(metric)
        if slope is not None:
            finest = np.argmin(spacing[good])
            anchor_x, anchor_y = spacing[good][finest], values[good][finest]
            ax.loglog(spacing[good], anchor_y * (spacing[good] / anchor_x) ** slope, ":",
                      color=color, label=f"theory, slope {slope:g}")
    ax.set_xlabel(r"$\Delta x = 1 / \mathrm{resolution}$")
    ax.set_ylabel("L1 error")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def trend_figure(frame, title: str, path: Path, baselines: dict[str, float] | None = None,
                 thresholds: dict[str, float] | None = None) -> Path | None:
    """Metric values over past runs (x: run id), one panel per metric, with
    the baseline (dashed) and the gate (dotted)."""
    if frame.empty or frame.run_id.nunique() < 1:
        return None
    metrics = list(dict.fromkeys(frame.metric))
    fig, axes = plt.subplots(len(metrics), 1, figsize=(WIDTH_IN, 1.6 * len(metrics) + 0.6),
                             squeeze=False, sharex=True)
    for ax, metric in zip(axes[:, 0], metrics, strict=True):
        data = frame[frame.metric == metric]
        ax.plot(data.run_id, data.value, "o-", ms=3, lw=1)
        if baselines and metric in baselines and baselines[metric] is not None:
            ax.axhline(baselines[metric], ls="--", color="tab:green", lw=1, label="baseline")
        if thresholds and thresholds.get(metric) is not None:
            ax.axhline(thresholds[metric], ls=":", color="tab:red", lw=1, label="gate")
        ax.set_ylabel(metric, fontsize=8)
        ax.tick_params(labelsize=7)
        shown = [v for v in list(data.value) + [(baselines or {}).get(metric),
                                                 (thresholds or {}).get(metric)]
                 if v is not None and np.isfinite(v)]
        if shown and min(shown) > 0:
            ax.set_yscale("log")
    axes[-1, 0].set_xlabel("run")
    axes[-1, 0].xaxis.get_major_locator().set_params(integer=True)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def performance_figure(labels: list[str], wall_times: list[float],
                       updates_per_s: list[float | None], path: Path) -> Path | None:
    """Wall time and particle updates per second of each case of the run."""
    if not labels:
        return None
    height = 0.22 * len(labels) + 1.0
    fig, (left, right) = plt.subplots(1, 2, figsize=(WIDTH_IN, height), sharey=True)
    y = np.arange(len(labels))
    left.barh(y, wall_times, color="tab:blue")
    left.set_xlabel("wall time [s]")
    left.set_yticks(y, labels, fontsize=7)
    left.invert_yaxis()
    rates = [np.nan if r is None else r for r in updates_per_s]
    right.barh(y, rates, color="tab:orange")
    right.set_xscale("log")
    right.xaxis.set_minor_formatter(NullFormatter())   # decades only: no crowded labels
    right.set_xlabel("particle updates per second")
    for ax in (left, right):
        ax.tick_params(axis="x", labelsize=7)
    fig.tight_layout()
    return _save(fig, path)


def wall_time_trend_figure(frame, path: Path) -> Path | None:
    """Total wall time of the cases of each past run."""
    if frame.empty:
        return None
    totals = frame.groupby("run_id")["value"].sum()
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 2.2))
    ax.plot(totals.index, totals.values, "o-", ms=3)
    ax.set_xlabel("run")
    ax.set_ylabel("total case wall time [s]", fontsize=8)
    ax.xaxis.get_major_locator().set_params(integer=True)
    fig.tight_layout()
    return _save(fig, path)

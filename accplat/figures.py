"""One drawing function per experiment kind, from a stored table and its metadata only (no simulation).

Analytic curves (the string-stability line, k_min) are drawn from the stored config's parameters with the
closed forms in accplat.stability, which are cheap and exact.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from . import stability  # noqa: E402
from .store import atomic_write_bytes  # noqa: E402

LABELS = {"alpha": r"$\alpha$ [1/s]", "k": r"$k$ [1/s]", "tau": r"$\tau$ [s]", "td": r"$t_d$ [s]", "xi": r"$\xi$"}


def _finish(fig, ax, meta: dict, out: Path, note: str) -> None:
    cfg = meta["config"]
    ax.set_title(cfg.get("title", ""), fontsize=10)
    caption = cfg.get("caption", "") + (" " + note if note else "")
    fig.text(0.01, 0.01, "\n".join(textwrap.wrap(caption, 120)) + f"\nconfig hash {meta['hash']}",
             fontsize=6.5, va="bottom", ha="left", color="0.25")
    atomic_write_bytes(out, lambda tmp: fig.savefig(tmp, dpi=130, format="png"))
    plt.close(fig)


def _new(height=5.6):
    fig, ax = plt.subplots(figsize=(7.2, height))
    fig.subplots_adjust(bottom=0.27, top=0.93, left=0.11, right=0.97)
    return fig, ax


def collision_boundary(table: pd.DataFrame, meta: dict, out: Path) -> None:
    cfg = meta["config"]
    sw, model = cfg["sweep"], cfg["model"]
    col, row = sw["column"], sw["row"]
    fig, ax = _new()
    x = table[col].to_numpy()
    b = table["boundary"].to_numpy()
    status = table["status"].to_numpy()
    lo, hi = sw["row_min"], sw["row_max"]
    top = np.where(status == "collides_to_row_max", hi, np.where(status == "no_collision", lo, b))
    ax.fill_between(x, lo, top, color="#f4b6b6", step=None, label="collision (H ≤ threshold)")
    ax.fill_between(x, top, hi, color="0.85", label="no collision")
    ok = status == "boundary"
    ax.plot(x[ok], b[ok], "s", color="tab:red", ms=4,
            label=f"simulated boundary (±{sw['resolution'] / 2:g} in {row})")
    if (col, row) == ("alpha", "k"):
        alpha = np.linspace(x.min(), x.max(), 400)
        h, xi = model["h"], model["xi"]
        ax.plot(alpha, (2 * (1 + xi) / h - alpha) / 2, color="tab:blue", lw=1.5,
                label=r"string stability $\alpha + 2k = 2(1+\xi)/h$")
        if cfg["leader"]["profile"] == "brake-to-stop":
            ax.plot(alpha, stability.k_min(alpha, h), color="k", lw=1.5, label=r"$k_{min}(\alpha)$")
    ax.set_xlim(x.min(), x.max())
    ax.set_ylim(lo, hi)
    ax.set_xlabel(LABELS.get(col, col))
    ax.set_ylabel(LABELS.get(row, row))
    ax.legend(fontsize=7, loc="upper right")
    nonmono = int((~table["monotone"]).sum())
    note = (f"Boundary: scan step {sw['scan_step']:g}, bisected to {sw['resolution']:g}; "
            f"{meta.get('kernel_runs', '?')} kernel runs; {nonmono} column(s) non-monotone.")
    _finish(fig, ax, meta, out, note)


def brake_closed_form(table: pd.DataFrame, meta: dict, out: Path) -> None:
    fig, ax = _new()
    a = table["alpha"]
    ax.plot(a, table["H_t0_closed"], color="tab:red", label=r"$H(t_0)$, Eq. 4.15")
    ax.plot(a, table["v_t0_closed"], color="tab:green", label=r"$v(t_0)$, Eq. 4.17 corrected (README)")
    ax.plot(a, table["v_bound_closed"], color="0.5", label=r"$\alpha H(t_0)/(h\gamma)$, Eq. 4.24")
    ax.plot(a, table["k_min"], color="tab:blue", label=r"$k_{min}(\alpha)$")
    ax.plot(a, table["H_t0_sim"], "o", mfc="none", color="tab:red", ms=4, label=r"$H(t_0)$, kernel")
    ax.plot(a, table["v_t0_sim"], "^", mfc="none", color="tab:green", ms=4, label=r"$v(t_0)$, kernel")
    hit = table["vehicle1_collided_sim"].to_numpy()
    if hit.any():
        ax.plot(a[hit], np.zeros(hit.sum()), "x", color="k", ms=5, label="kernel: vehicle 1 collides")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel(LABELS["alpha"])
    ax.set_ylabel("m, m/s, 1/s")
    ax.set_xlim(a.min(), a.max())
    ax.legend(fontsize=7, loc="lower right", ncol=2)
    _finish(fig, ax, meta, out, "")


FIGURES = {"collision_boundary": collision_boundary, "brake_closed_form": brake_closed_form}


def _edges(values: np.ndarray) -> np.ndarray:
    mid = (values[1:] + values[:-1]) / 2
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


def stability_map(table: pd.DataFrame, meta: dict, out: Path) -> None:
    """One panel per panel value: region classes from G, collision cells from the kernel, boundary markers."""
    cfg = meta["config"]
    sw = cfg["sweep"]
    pname, xname, yname = sw["panel"] or "panel", sw["x"], sw["y"]
    threshold = cfg["numerics"]["collision_threshold"]
    panels = list(sw["panel_values"])
    n = len(panels)
    ncols = min(n, 2)
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.2 * ncols if n > 1 else 7.2, 4.3 * nrows + 1.4), squeeze=False)
    fig.subplots_adjust(bottom=0.09 + 0.5 / (nrows + 1), top=0.86 if nrows == 1 else 0.9, left=0.08, right=0.98,
                        hspace=0.3, wspace=0.15)
    xs, ys = np.sort(table[xname].unique()), np.sort(table[yname].unique())

    def grid(sub: pd.DataFrame, column: str) -> np.ndarray:
        g = sub.pivot_table(index=yname, columns=xname, values=column, aggfunc="first")
        return g.reindex(index=ys, columns=xs).to_numpy()

    outline = None
    if sw["outline"]:
        sub = table[np.isclose(table[pname], sw["outline"][0])]
        outline = (grid(sub, "string_stable").astype(bool) & ~grid(sub, "collided").astype(bool)).astype(float)
    from matplotlib.colors import ListedColormap

    cmap = ListedColormap(["white", "0.45", "0.8"])  # stable, oscillatory, unstable
    for i, value in enumerate(panels):
        ax = axes[i // ncols][i % ncols]
        sub = table[np.isclose(table[pname], value)]
        stable = grid(sub, "string_stable").astype(bool)
        osc = grid(sub, "oscillatory").astype(bool)
        cls = np.where(~stable, 2, np.where(osc, 1, 0))
        ax.pcolormesh(_edges(xs), _edges(ys), cls, cmap=cmap, vmin=0, vmax=2, shading="flat")
        coll = grid(sub, "collided").astype(bool)
        ax.pcolormesh(_edges(xs), _edges(ys), np.where(coll, 1.0, np.nan), cmap=ListedColormap(["tab:blue"]),
                      alpha=0.45, shading="flat")
        if threshold != 0:
            literal = (grid(sub, "min_headway") <= 0).astype(float)
            ax.contour(xs, ys, literal, levels=[0.5], colors="navy", linestyles="--", linewidths=0.9)
        ax.contour(xs, ys, stable.astype(float), levels=[0.5], colors="0.3", linewidths=1.2)
        if outline is not None:
            ax.contour(xs, ys, outline, levels=[0.5], colors="tab:red", linewidths=1.6)
        cols = sub.groupby(xname).first().reset_index()
        ok = cols["boundary_status"] == "boundary"
        mid = (cols["boundary_safe"] + cols["boundary_collision"]) / 2
        ax.plot(cols[xname][ok], mid[ok], "s", color="tab:red", ms=3)
        ax.set_xlabel(LABELS.get(xname, xname))
        ax.set_ylabel(LABELS.get(yname, yname))
        if sw["panel"]:
            ax.set_title(f"{LABELS.get(pname, pname)} = {value:g}", fontsize=9)
    for j in range(n, nrows * ncols):
        axes[j // ncols][j % ncols].axis("off")
    from matplotlib.patches import Patch
    from matplotlib.lines import Line2D

    handles = [Patch(color="0.8", label="string unstable"), Patch(color="0.45", label="string stable, resonant |G|"),
               Patch(color="tab:blue", alpha=0.45, label=f"collision (H <= {threshold:g} m)"),
               Line2D([], [], marker="s", ls="", color="tab:red", label="smallest collision value (bisected)")]
    if threshold != 0:
        handles.append(Line2D([], [], color="navy", ls="--", label="collision with H <= 0 (paper)"))
    if outline is not None:
        handles.append(Line2D([], [], color="tab:red", label=f"stable & collision-free, {pname} = {sw['outline'][0]:g}"))
    fig.suptitle(cfg.get("title", ""), fontsize=10, y=0.995)
    fig.legend(handles=handles, loc="upper center", ncol=3, fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, 0.965))
    caption = cfg.get("caption", "") + (f" Grid {len(xs)} x {len(ys)} per panel; boundary resolution "
                                        f"{sw['boundary_resolution']:g}; {meta.get('kernel_runs', '?')} kernel runs.")
    width = int(17 * fig.get_size_inches()[0])  # characters per caption line that fit the figure
    fig.text(0.01, 0.005, "\n".join(textwrap.wrap(caption, width)) + f"\nconfig hash {meta['hash']}",
             fontsize=6.5, va="bottom", ha="left", color="0.25")
    atomic_write_bytes(out, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)


FIGURES["stability_map"] = stability_map


def perturbation(table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Figs. 9-10: velocity (and acceleration) against time of the chosen vehicles."""
    cfg = meta["config"]
    sw = cfg["sweep"]
    vehicles = [int(v) for v in sw["plot_vehicles"]]
    a_max = cfg["model"]["a_max"]
    summary = table.groupby("vehicle").first()
    if sw["style"] == "panels":
        fig, axes = plt.subplots(len(vehicles), 1, figsize=(7.2, 2.3 * len(vehicles) + 1.6), sharex=True)
        axes = np.atleast_1d(axes)
        fig.subplots_adjust(bottom=0.2, top=0.93, left=0.1, right=0.9, hspace=0.25)
        for ax, n in zip(axes, vehicles):
            sub = table[table["vehicle"] == n]
            ax.plot(sub["t"], sub["v"], color="tab:blue")
            ax.set_ylabel("v [m/s]", color="tab:blue")
            ax2 = ax.twinx()
            ax2.plot(sub["t"], sub["a"], color="tab:red")
            ax2.axhline(a_max, color="tab:red", lw=0.5, ls=":")
            ax2.axhline(-a_max, color="tab:red", lw=0.5, ls=":")
            ax2.set_ylabel(r"a [m/s$^2$]", color="tab:red")
            reach = "reaches" if summary.loc[n, "reaches_a_max"] else "stays below"
            ax.set_title(f"vehicle {n}: peak |a| = {summary.loc[n, 'peak_abs_a']:.6f} m/s² ({reach} a_max)", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        ax = axes[0]
    else:
        fig, ax = _new(6.0)
        for i, n in enumerate(vehicles):
            sub = table[table["vehicle"] == n]
            ax.plot(sub["t"], sub["v"] + i * sw["offset"], label=f"vehicle {n} (+{i * sw['offset']:g} m/s), "
                    f"max |v - v0| = {summary.loc[n, 'max_abs_dv']:.2f} m/s")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("v [m/s], offset")
        ax.legend(fontsize=7)
    above, below = meta.get("critical_v1_above"), meta.get("critical_v1_below")
    crit = (f"Critical v_1 (first collision, bisected to {meta.get('critical_resolution', 0):g} m/s): "
            f"{above:.2f} m/s above, {below:.2f} m/s below." if above and below else "")
    fig.suptitle(cfg.get("title", ""), fontsize=10)
    caption = cfg.get("caption", "") + " " + crit
    fig.text(0.01, 0.01, "\n".join(textwrap.wrap(caption, 120)) + f"\nconfig hash {meta['hash']}",
             fontsize=6.5, va="bottom", ha="left", color="0.25")
    atomic_write_bytes(out, lambda tmp: fig.savefig(tmp, dpi=130, format="png"))
    plt.close(fig)


def perturbation_region(table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Fig. 11: the (dx, dv) boundary of recoverable, collision-free perturbations, one curve per variant."""
    fig, ax = _new(6.0)
    colours = ["tab:blue", "tab:red", "tab:green", "tab:purple"]
    for v, sub in table.groupby("variant"):
        sub = sub.sort_values("angle")
        first = sub.iloc[0]
        label = (f"tau = {first['tau']:g} s, t_d = {first['td']:g} s, xi = {first['xi']:g}"
                 + (" (instantaneous)" if first["tau"] == first["td"] == 0 else ""))
        ax.plot(np.r_[sub["dx"], sub["dx"].iloc[:1]], np.r_[sub["dv"], sub["dv"].iloc[:1]], "-o", ms=2,
                color=colours[int(v) % len(colours)], label=label)
    ax.axhline(0, color="k", lw=0.4)
    ax.axvline(0, color="k", lw=0.4)
    ax.set_xlabel(r"$\Delta x$ of vehicle 1 [m] (> 0: moved forward, towards the leader)")
    ax.set_ylabel(r"$\Delta v$ of vehicle 1 [m/s]")
    ax.legend(fontsize=7)
    note = f"Radius bisected to {meta.get('resolution', 0):g} (scaled units); {meta.get('kernel_runs', '?')} kernel runs."
    _finish(fig, ax, meta, out, note)


FIGURES["perturbation"] = perturbation
FIGURES["perturbation_region"] = perturbation_region

"""`vlalens figures`: the results pages' plots as small static PNG files (docs/img/).

matplotlib with its Agg backend draws offline, with no browser and nothing to download; plotly's static
export (what `vlalens report`'s interactive figures would need) wants kaleido plus a Chrome of its own,
neither of which `make setup` installs. Sources, one figure set each:

- a results dir (`vlalens sweep`, `vlalens reproduce`'s runs/reproduce/<table>): summarised exactly as
  `vlalens report` does (core.experiments.report.summarize);
- a claims table (assets/claims.yaml): the value, 95 % interval and n each cell was measured with, so a
  fresh clone rebuilds the committed images without rerunning anything;
- `vlalens density --json` output (a list of per-layer rows) and `vlalens attribute --out` JSON, or the
  compact copies of both that `--data DIR` writes (docs/results/data/);
- a compare pair's folder from `vlalens export` (its side_by_side.gif, cut to a small shared palette).

A figure is drawn only where its data has something to show: a sweep of a baseline and prompts has no α
axis, so no open/closed-ratio curve.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from core.experiments.figures_analysis import BLUE, GREEN, GREY, RED
from core.paths import REPO

DATA = REPO / "docs" / "results" / "data"


# ----- summaries: one row per (condition, α) with the columns report.summarize gives ----------------------

def summary_from_claims(table: dict):
    """A claims table as report.summarize-style rows: value and `ci` of each cell in the column its metric
    fills (open_ratio, mean_disp_mean, success_rate, d_spd_base, d_spd_rand, ratio_vs_rand)."""
    import pandas as pd

    controls = table.get("controls") or {}
    rows: dict[tuple, dict] = {}
    for c in table.get("cells") or []:
        if "command" in c or "instruction" in c:
            continue
        cond = c.get("condition", "baseline")
        alpha = math.nan if c.get("alpha") is None else float(c["alpha"])
        key = (cond, alpha)
        row = rows.setdefault(key, dict(condition=cond, alpha=alpha, n=c.get("n", 0), control=controls.get(cond, ""),
                                        label=cond if math.isnan(alpha) else f"{cond} α={alpha:g}"))
        metric, over = c.get("metric", table.get("metric", "open_ratio")), c.get("over")
        col = {"open_ratio": "open_ratio", "success": "success_rate"}.get(metric)
        if metric.startswith("mean:mean_disp"):
            col = "mean_disp_mean"
        elif metric.startswith("d:mean_disp"):
            col = "d_spd_base" if (over or {}).get("condition", "baseline") == "baseline" else "d_spd_rand"
        elif metric == "open_ratio" and over:
            col = "ratio_vs_rand"
        if col is None:
            continue
        lo, hi = c.get("ci") or (math.nan, math.nan)
        base = col[: -len("_mean")] if col.endswith("_mean") else col.replace("_rate", "")
        row[col], row[f"{base}_lo"], row[f"{base}_hi"] = float(c["claimed"]), float(lo), float(hi)
        if metric == "success":
            row["success_k"] = round(float(c["claimed"]) * int(c.get("n", 0)))
    return pd.DataFrame(list(rows.values()))


def summary_from_results(results_dir: str | Path, n_boot: int = 2000):
    from core.experiments.report import summarize
    from core.experiments.store import ResultStore

    df = ResultStore(results_dir).rollouts()
    if df is None or not len(df):
        raise FileNotFoundError(f"no results in {str(results_dir)!r} (expected rollouts.parquet or parts/rollouts/)")
    return summarize(df, n_boot=n_boot)


# ----- drawing --------------------------------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.spines.top": False, "axes.spines.right": False})
    return plt


def _plain_ticks(axis) -> None:
    """Log and symlog axes labelled 0.5, 1, 10, not 10^0."""
    from matplotlib.ticker import FuncFormatter

    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(FuncFormatter(lambda v, _: ""))


def _col(s, name):
    return s[name].to_numpy(dtype=float) if name in s else np.full(len(s), np.nan)


def _errbar(ax, x, s, key, **kw):
    """Points with their 95 % interval; rows without a value are skipped."""
    v, lo, hi = _col(s, key), _col(s, f"{key}_lo"), _col(s, f"{key}_hi")
    ok = np.isfinite(v)
    if not ok.any():
        return
    err = np.vstack([np.where(np.isfinite(lo), v - lo, 0), np.where(np.isfinite(hi), hi - v, 0)])[:, ok]
    ax.errorbar(np.asarray(x, dtype=float)[ok], v[ok], yerr=err, capsize=3, marker="o", **kw)


def _baseline_band(ax, s, key="open_ratio"):
    b = s[s["alpha"].isna() & (s["condition"] == "baseline")]
    if len(b) and np.isfinite(_col(b, key)).any():
        v, lo, hi = (float(_col(b, k)[0]) for k in (key, f"{key}_lo", f"{key}_hi"))
        ax.axhline(v, color=GREY, ls="--", lw=1, label=f"baseline {v:.2f}")
        if np.isfinite(lo):
            ax.axhspan(lo, hi, color=GREY, alpha=0.12, lw=0)


def ratio_curves(s, title: str):
    """Seed A Fig. 3: open/closed ratio vs α (log axis), one line per steered condition, baseline band."""
    from core.experiments.report import has_ratio_curve

    if not has_ratio_curve(s):
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for cond, c in s[s["alpha"].notna()].groupby("condition", sort=False):
        c = c.sort_values("alpha")
        _errbar(ax, c["alpha"], c, "open_ratio", label=cond)
    _baseline_band(ax, s)
    ax.set_yscale("log")
    _plain_ticks(ax.yaxis)
    ax.set(xlabel="α", ylabel="open / closed gripper steps", title=f"{title} (error bars: bootstrap 95 % CI)")
    ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    return fig


def ratio_vs_controls(s, title: str):
    """Each named steer beside its matched random control, one panel per steer (log axis)."""
    def drawable(c):
        rows = s[(s["condition"] == c) & s["alpha"].notna()]
        return rows["control"].astype(str).ne("").any() and np.isfinite(_col(rows, "open_ratio")).any()

    named = [c for c in dict.fromkeys(s["condition"]) if drawable(c)]
    if not named:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(named), figsize=(3.4 * len(named) + 0.6, 3.4), sharey=True, squeeze=False)
    for ax, cond in zip(axes[0], named):
        c = s[(s["condition"] == cond) & s["alpha"].notna()].sort_values("alpha")
        ctrl_name = str(c["control"].iloc[0]).split(",")[0]
        r = s[(s["condition"] == ctrl_name) & s["alpha"].notna()].sort_values("alpha")
        _errbar(ax, c["alpha"] - 0.4, c, "open_ratio", color=BLUE, label=cond)
        _errbar(ax, r["alpha"] + 0.4, r, "open_ratio", color=GREY, ls=":", label=f"{ctrl_name} (matched random)")
        for a, v, lo, hi in zip(c["alpha"], _col(c, "ratio_vs_rand"), _col(c, "ratio_vs_rand_lo"),
                                _col(c, "ratio_vs_rand_hi")):
            if np.isfinite(v):
                star = "*" if lo > 1 or hi < 1 else ""
                ax.annotate(f"÷{v:.2f}{star}", (a, 1), xycoords=("data", "axes fraction"), ha="center", va="top",
                            fontsize=7)
        _baseline_band(ax, s)
        ax.set_yscale("log")
        _plain_ticks(ax.yaxis)
        ax.set(xlabel="α", title=cond)
        ax.legend(frameon=False, fontsize=7, loc="upper left", bbox_to_anchor=(0, 0.93))
    axes[0][0].set_ylabel("open / closed gripper steps")
    fig.suptitle(title + "  (÷ = ratio over the control's; * = its 95 % CI excludes 1)", fontsize=9)
    fig.tight_layout()
    return fig


def effects(s, title: str):
    """Cohen's d of speed against the baseline (filled) and against the matched random control (open), with
    95 % CIs, and success beside each effect: a steer that moves speed only by breaking the task shows it."""
    rows = s[(s["condition"] != "baseline") & np.isfinite(_col(s, "d_spd_base"))]
    if not len(rows):
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.6, max(2.6, 0.28 * len(rows) + 1.6)))
    y = np.arange(len(rows))[::-1]
    for key, face, lab, dy in (("d_spd_base", BLUE, "d vs baseline", 0.15), ("d_spd_rand", "white", "d vs matched random",
                                                                          -0.15)):
        v, lo, hi = _col(rows, key), _col(rows, f"{key}_lo"), _col(rows, f"{key}_hi")
        ok = np.isfinite(v)
        if ok.any():
            ax.errorbar(v[ok], y[ok] + dy, xerr=np.vstack([v - lo, hi - v])[:, ok], fmt="o", mfc=face, color=BLUE,
                        capsize=2, ms=4, lw=1, label=lab)
    ax.axvline(0, color=GREY, lw=0.8)
    ax.set_yticks(y, rows["label"].tolist())
    k, n = _col(rows, "success_k"), _col(rows, "n")
    succ = [f"{int(a)}/{int(b)}" if np.isfinite(a) else "" for a, b in zip(k, n)]
    for yy, t in zip(y, succ):
        ax.annotate(t, (1.01, yy), xycoords=("axes fraction", "data"), va="center", fontsize=7,
                    color=RED if t.startswith("0/") else "black")
    ax.annotate("success", (1.01, y[0] + 0.9), xycoords=("axes fraction", "data"), fontsize=7)
    ax.set_xscale("symlog", linthresh=2)
    _plain_ticks(ax.xaxis)
    ax.set(xlabel="Cohen's d of mean eef speed (symlog axis; 95 % bootstrap CI)", title=title)
    ax.legend(frameon=False, fontsize=7, loc="lower left")
    return fig  # margins: _save's bbox_inches="tight" (tight_layout cannot fit the success column)


def speed_vs_alpha(s, title: str):
    """Mean eef speed (top) and success (bottom) against α for each steered condition that has a matched
    control with α, beside that control (all its draws), the baseline's band and the prompts as levels."""
    steered = [c for c in dict.fromkeys(s.loc[s["alpha"].notna(), "condition"])
               if (ctl := str(s.loc[s["condition"] == c, "control"].iloc[0] or "")) and (s["condition"] == ctl).any()]
    if not steered:
        return None
    plt = _plt()
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(6.6, 5.6), sharex=True, gridspec_kw=dict(height_ratios=[3, 2]))
    mm = s.assign(spd=_col(s, "mean_disp_mean") * 1000, spd_lo=_col(s, "mean_disp_lo") * 1000,
                  spd_hi=_col(s, "mean_disp_hi") * 1000, suc=_col(s, "success_rate"), suc_lo=_col(s, "success_lo"),
                  suc_hi=_col(s, "success_hi"))
    colours = [BLUE, RED, GREEN, "#9467bd"]
    for i, cond in enumerate(steered):
        ctl = str(s.loc[s["condition"] == cond, "control"].iloc[0])
        for name, kw in ((cond, dict(color=colours[i % 4])), (ctl, dict(color=GREY, ls="--", mfc="white"))):
            g = mm[(mm["condition"] == name) & mm["alpha"].notna()].sort_values("alpha")
            _errbar(ax, g["alpha"], g, "spd", label=name, ms=4, lw=1, **kw)
            _errbar(bx, g["alpha"], g, "suc", ms=4, lw=1, **kw)
    _baseline_band(ax, mm, "spd")
    _baseline_band(bx, mm, "suc")
    levels = mm[mm["alpha"].isna() & (mm["condition"] != "baseline") & ~mm["condition"].str.startswith("target")]
    for (_, r), ls in zip(levels.iterrows(), (":", "-.", (0, (1, 3)))):
        if np.isfinite(r["spd"]):
            ax.axhline(r["spd"], color="black", ls=ls, lw=0.9, label=f"{r['condition']} {r['spd']:.2f}")
    ax.axvline(0, color=GREY, lw=0.6)
    ax.set(ylabel="mean eef speed (mm/step; 95 % CI)", title=title)
    bx.set(xlabel="α", ylabel="success (Wilson 95 %)", ylim=(-0.05, 1.05))
    ax.legend(frameon=False, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1))
    return fig


# Panels of the dashboard screenshot (assets/screenshots/dashboard.png, 1400 x 900, `make screenshot`):
# number, label, (x0, y0, x1, y1) in pixels. docs/dashboard.md explains each number.
PANELS = [(1, "Run", (10, 64, 324, 236)), (2, "Steering", (10, 240, 324, 742)), (3, "Task; Replay, sweep, export",
          (10, 746, 324, 818)), (4, "3D scene + what-if paths", (336, 0, 954, 900)), (5, "what-if summary",
          (956, 66, 1362, 124)), (6, "random controls", (956, 124, 1362, 146)), (7, "live metrics", (956, 150, 1362, 382)),
          (8, "co-activation + cancel", (956, 386, 1362, 594)), (9, "policy camera", (956, 600, 1362, 798)),
          (10, "Analyse rail", (1362, 30, 1400, 210))]


def annotated_screenshot(path: Path, numbered: bool = True):
    """The dashboard screenshot (as JPEG: a fifth of the PNG's size), with its panels numbered (the key is in
    docs/dashboard.md) or plain."""
    if not path.is_file():
        return None
    plt = _plt()
    img = plt.imread(path)
    h, w = img.shape[:2]
    fig = plt.figure(figsize=(w / 140, h / 140))
    ax = fig.add_axes([0, 0, 1, 1])
    ax.imshow(img)
    ax.set_axis_off()
    for k, _, (x0, y0, x1, y1) in PANELS if numbered else []:
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.6, ec="#e8590c"))
        ax.annotate(str(k), (min(x0 + 4, w - 30), y0 + 4), ha="left", va="top", fontsize=11, weight="bold",
                    color="white", bbox=dict(boxstyle="circle,pad=0.25", fc="#e8590c", ec="none"))
    return fig


# ----- the command ----------------------------------------------------------------------------------------

def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    # A screenshot is a photo-like image: JPEG keeps it small; plots stay PNG (sharp lines, few colours).
    fig.savefig(path, dpi=110, bbox_inches="tight", **({"pil_kwargs": {"quality": 80}} if path.suffix == ".jpg" else {}))
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def _sweep_figures(s, name: str, title: str, out: Path, metric: str | None = None) -> list[Path]:
    """The figures a summary supports: vs controls (or the plain ratio curves) and the speed effects; a
    known table's metric (open_ratio, mean:...) picks the ones about what it measures."""
    figs = []
    if not len(s):
        return figs
    if metric is None or metric == "open_ratio":
        f = ratio_vs_controls(s, title)
        if f is not None:
            figs.append(_save(f, out / f"{name}_vs_controls.png"))
        else:
            f = ratio_curves(s, title)
            if f is not None:
                figs.append(_save(f, out / f"{name}_open_ratio.png"))
    if metric is None or metric.startswith("mean:"):
        f = effects(s, title)
        if f is not None:
            figs.append(_save(f, out / f"{name}_effects.png"))
        f = speed_vs_alpha(s, title)
        if f is not None:
            figs.append(_save(f, out / f"{name}_speed_vs_alpha.png"))
    return figs


def small_gif(src: Path, dst: Path, colours: int = 32) -> Path:
    """A `vlalens export` side-by-side GIF cut to one shared palette of `colours` (no dither): ~1/6 the size,
    so a README can carry it (the MP4 beside it stays the full-quality copy)."""
    from PIL import Image, ImageSequence

    im = Image.open(src)
    frames = [f.convert("RGB") for f in ImageSequence.Iterator(im)]
    palette = frames[len(frames) // 2].quantize(colors=colours, method=Image.Quantize.MEDIANCUT)
    q = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    dst.parent.mkdir(parents=True, exist_ok=True)
    q[0].save(dst, save_all=True, append_images=q[1:], duration=im.info.get("duration", 100), loop=0, optimize=True)
    return dst


def _load_json(path: Path):
    data = json.loads(path.read_text())
    if isinstance(data, list) and data and "lexical" in data[0]:
        return "density", data
    for key, kind in (("kinds", "tokens"), ("deletion", "saliency"), ("rows", "attribution")):
        if isinstance(data, dict) and (key in data or data.get("kind") == kind):
            return kind, data
    raise ValueError(f"{path}: not a `vlalens density --json`, `vlalens attribute --out` or `vlalens saliency` file")


def _json_figure(kind: str, data):
    """(compact data, figure or None, file stem) of one JSON source."""
    from core.experiments import figures_analysis

    return getattr(figures_analysis, f"{kind}_figure")(data, _plt())


def build_figures(sources: list[str] | None = None, out: str | Path = "docs/img", data_out: str | Path | None = None,
                  claims: str | Path | None = None, n_boot: int = 2000) -> list[Path]:
    """Write every figure the sources support into `out`; with no sources, those of assets/claims.yaml's
    sweep tables and of docs/results/data/*.json. `data_out` also gets the compact data of JSON sources."""
    from core.experiments.reproduce import CLAIMS, load_claims

    out = Path(out)
    written: list[Path] = []
    tables = load_claims(claims or CLAIMS)
    if not sources:
        for name, t in tables.items():
            if t.get("sweep"):
                written += _sweep_figures(summary_from_claims(t), name, t.get("title", name).split(":")[0], out,
                                          t.get("metric", "open_ratio"))
        sources = [str(p) for p in sorted(DATA.glob("*.json"))]
        for numbered, stem in ((False, "dashboard"), (True, "dashboard_annotated")):
            f = annotated_screenshot(REPO / "assets" / "screenshots" / "dashboard.png", numbered)
            if f is not None:
                written.append(_save(f, out / f"{stem}.jpg"))
    for src in sources:
        p = Path(src)
        if p.is_dir() and (p / "side_by_side.gif").is_file():  # a compare pair from `vlalens export`
            written.append(small_gif(p / "side_by_side.gif", out / "side_by_side.gif"))
            continue
        if p.is_dir() and (p / "maps.npz").is_file():  # a `vlalens saliency --out` dir
            p = p / "summary.json"
        elif p.is_dir():  # a reproduce dir is named after its table: draw what that table measures
            t = tables.get(p.name, {})
            written += _sweep_figures(summary_from_results(p, n_boot=n_boot), p.name, f"{p.name} (vlalens sweep)", out,
                                      t.get("metric", "open_ratio") if t else None)
            continue
        if not p.is_file():
            raise FileNotFoundError(f"figure source {src!r}: no such results dir or JSON file")
        compact, f, stem = _json_figure(*_load_json(p))
        if f is not None:
            written.append(_save(f, out / f"{stem}.png"))
        if data_out:
            Path(data_out).mkdir(parents=True, exist_ok=True)
            (Path(data_out) / f"{stem}.json").write_text(json.dumps(compact, indent=1) + "\n")
    return written

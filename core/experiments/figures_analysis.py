"""Figures of the analyses (`vlalens figures`, beside core/experiments/figures.py's sweep figures), each from
its command's JSON: semantic density per layer (`vlalens density --json`), attribution per layer with its
check against real patching (`vlalens attribute --out`), the token-type split (`vlalens attribute --by token
--out`) and the saliency deletion and insertion curves (`vlalens saliency`'s summary.json). Each
`<kind>_figure(data, plt)` takes the JSON and figures.py's pyplot and returns (compact data, figure or None,
file stem)."""

from __future__ import annotations

BLUE, GREY, RED, GREEN = "#1f77b4", "#555555", "#d62728", "#2ca02c"  # the palette of every docs figure
KIND_COLOURS = {"text": BLUE, "image": "#ff7f0e", "state": GREEN}


def density_figure(rows: list[dict], plt, title: str = "Semantic density per layer, with its null"):
    if not rows:
        return rows, None, "density"
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    x = [r["layer"] for r in rows]
    for key, color in (("lexical", BLUE), ("embedding", GREEN)):
        ax.plot(x, [100 * r[key] for r in rows], marker="o", ms=3, color=color, label=key)
        ax.plot(x, [100 * r[f"{key}_null"] for r in rows], ls="--", color=color, alpha=0.6, label=f"{key} null")
    ax.set(xlabel="layer", ylabel="% of value vectors coherent", title=title)
    ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    return rows, fig, "density"


def attribution_layers(data: dict) -> dict:
    """Compact form of an attribution JSON: Σ|attribution| of the neurons per layer, plus the check."""
    if "layers" in data:
        return data
    per: dict[int, float] = {}
    for r in data["rows"]:
        if r["kind"] == "neuron" and r["attribution"] is not None:
            per[r["layer"]] = per.get(r["layer"], 0.0) + abs(r["attribution"])
    keep = ("metric", "contrast", "n_frames", "metric_pos", "metric_neg", "frames_from")
    return dict(kind="attribution", meta={k: v for k, v in data["meta"].items() if k in keep},
                layers=[dict(layer=k, abs_attribution=round(v, 6)) for k, v in sorted(per.items())],
                check=data.get("check"))


def attribution_figure(data: dict, plt):
    """Where the manner word's effect runs (Σ|attribution| per layer) and how well the linear estimate
    matches real patching (the check), side by side."""
    data = attribution_layers(data)
    stem = f"attribution_{data['meta'].get('metric', 'metric')}"
    if not data["layers"]:
        return data, None, stem
    check = data.get("check")
    fig, axes = plt.subplots(1, 2 if check else 1, figsize=(9 if check else 5.6, 3.3), squeeze=False)
    ax = axes[0][0]
    ax.bar([r["layer"] for r in data["layers"]], [r["abs_attribution"] for r in data["layers"]], color=BLUE)
    m = data["meta"]
    ax.set(xlabel="layer", ylabel="Σ |attribution| of its neurons")
    ax.set_title(f"where the contrast's effect on {m.get('metric')} runs ({m.get('n_frames')} frames)", fontsize=9)
    if check:
        ax = axes[0][1]
        pts = check["rows"]
        for top, color, lab in ((True, BLUE, "top by attribution"), (False, GREY, "random")):
            p = [r for r in pts if r["top"] == top]
            ax.scatter([r["estimate"] for r in p], [r["actual"] for r in p], s=12, color=color, label=lab)
        lim = max(max(abs(r["estimate"]), abs(r["actual"])) for r in pts) * 1.1
        ax.plot([-lim, lim], [-lim, lim], color=GREY, lw=0.8, ls="--")
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.set(xlabel="linear estimate", ylabel="real patching")
        ax.set_title(f"{check['n_neurons']} neurons × {check['n_frames']} frames: Pearson {check['pearson']:.3f}, "
                     f"Spearman {check['spearman']:.3f}", fontsize=9)
        ax.legend(frameon=False, fontsize=7)
    fig.tight_layout()
    return data, fig, stem


def tokens_compact(data: dict) -> dict:
    """Per layer and token type (text / image / state): the summed attribution, and the settings."""
    if data.get("kind") == "tokens":
        return data
    keep = ("metric", "contrast", "n_frames", "metric_pos", "metric_neg")
    return dict(kind="tokens", meta={k: data["meta"].get(k) for k in keep},
                kinds=[dict(layer=int(r["layer"]), kind=r["kind"], attribution=round(float(r["attribution"]), 7))
                       for r in data["kinds"]])


def tokens_figure(data: dict, plt):
    """One stacked bar per layer: the contrast's attribution through text, image and state tokens (signed;
    a layer whose types pull both ways shows bars on both sides of 0)."""
    data = tokens_compact(data)
    rows = data["kinds"]
    if not rows:
        return data, None, "tokens"
    layers = sorted({r["layer"] for r in rows})
    fig, ax = plt.subplots(figsize=(7.2, 3.2))
    pos = {l: 0.0 for l in layers}
    neg = {l: 0.0 for l in layers}
    for kind, colour in KIND_COLOURS.items():
        vals = {r["layer"]: r["attribution"] for r in rows if r["kind"] == kind}
        if not vals:
            continue
        xs = [l for l in layers if l in vals]
        bottoms = [pos[l] if vals[l] >= 0 else neg[l] for l in xs]
        ax.bar(xs, [vals[l] for l in xs], bottom=bottoms, color=colour, label=f"{kind} tokens", width=0.8)
        for l in xs:
            if vals[l] >= 0:
                pos[l] += vals[l]
            else:
                neg[l] += vals[l]
    m = data["meta"]
    ax.axhline(0, color=GREY, lw=0.6)
    if m.get("metric_pos") is not None and m.get("metric_neg") is not None:
        ax.axhline(m["metric_pos"] - m["metric_neg"], color=GREY, lw=0.8, ls="--",
                   label="the prompts' effect (m⁺ − m⁻)")
    ax.set(xlabel="layer (residual stream entering it)", ylabel="attribution (Δ metric)")
    contrast = " vs ".join(f"“{c.replace('{t}', '…').strip()}”" for c in m.get("contrast") or [])
    ax.set_title(f"{m.get('metric')}: {contrast}, {m.get('n_frames')} frames — which inputs carry the effect",
                 fontsize=9)
    ax.legend(frameon=False, fontsize=7)
    fig.tight_layout()
    return data, fig, f"tokens_{m.get('metric', 'metric')}"


def saliency_figure(data: dict, plt):
    """|Δ metric| when each map's top-k cells are deleted from the frame or inserted into the baseline image,
    with each baseline, against k random cells (mean over frames): one panel per test and baseline."""
    if not data.get("deletion"):
        return data, None, "saliency"
    ks = data["ks"]
    fig, axes = plt.subplots(2, 2, figsize=(8.4, 5.6), sharex=True)
    for row, test in zip(axes, ("deletion", "insertion")):
        for ax, (base, c) in zip(row, data[test].items()):
            ax.plot(ks, c["random_curve"], color=GREY, marker="o", ls="--", label=f"random ({data['draws']} draws)")
            for m, colour in zip(c["maps"], (BLUE, RED, GREEN)):
                s = c["maps"][m]
                ax.plot(ks, s["top_curve"], color=colour, marker="o",
                        label=f"{m} {s['excess']:+.3f} [{s['ci'][0]:+.3f}, {s['ci'][1]:+.3f}]"
                              f"{'' if s['faithful'] else ', not above random'}")
            whose = "the maps' baseline" if c["own"] else "not the maps' baseline"
            ax.set_title(f"{test}, {base} ({whose})", fontsize=9)
            ax.set(xticks=ks, ylabel=f"|Δ {data['metric']}|")
            ax.legend(frameon=False, fontsize=6.5, title="excess over random [95 % CI]", title_fontsize=6.5)
    for ax in axes[-1]:
        ax.set_xlabel("cells changed (k)")
    fig.suptitle(f"saliency maps checked against random cells ({data['n_frames']} frames, maps made with the "
                 f"{data['baseline']} baseline)", fontsize=9)
    fig.tight_layout()
    return data, fig, f"saliency_{data['metric'].replace(':', '')}"

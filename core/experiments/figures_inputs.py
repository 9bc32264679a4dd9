"""Figures of where the action comes from (`vlalens figures`, beside core/experiments/figures.py):
the token-type split of `vlalens attribute --by token --out` and the deletion curves of `vlalens saliency`
(its summary.json). Each takes the command's JSON and figures.py's pyplot, and returns (compact data,
figure or None, file stem)."""

from __future__ import annotations

KIND_COLOURS = {"text": "#1f77b4", "image": "#ff7f0e", "state": "#2ca02c"}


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
    ax.axhline(0, color="#555555", lw=0.6)
    if m.get("metric_pos") is not None and m.get("metric_neg") is not None:
        ax.axhline(m["metric_pos"] - m["metric_neg"], color="#555555", lw=0.8, ls="--",
                   label="the prompts' effect (m⁺ − m⁻)")
    ax.set(xlabel="layer (residual stream entering it)", ylabel="attribution (Δ metric)")
    contrast = " vs ".join(f"“{c.replace('{t}', '…').strip()}”" for c in m.get("contrast") or [])
    ax.set_title(f"{m.get('metric')}: {contrast}, {m.get('n_frames')} frames — which inputs carry the effect",
                 fontsize=9)
    ax.legend(frameon=False, fontsize=7)
    fig.tight_layout()
    return data, fig, f"tokens_{m.get('metric', 'metric')}"


def saliency_figure(data: dict, plt):
    """|Δ metric| when each map's top-k cells are replaced, against k random cells (mean over frames)."""
    if not data.get("deletion"):
        return data, None, "saliency"
    ks = data["ks"]
    fig, ax = plt.subplots(figsize=(5.4, 3.2))
    ax.plot(ks, data["random_curve"], color="#555555", marker="o", ls="--", label=f"random cells ({data['draws']} draws)")
    for m, colour in zip(data["deletion"], ("#1f77b4", "#d62728", "#2ca02c")):
        s = data["deletion"][m]
        verdict = "above random" if s["faithful"] else "not above random"
        ax.plot(ks, s["top_curve"], color=colour, marker="o",
                label=f"{m}: excess {s['excess']:.3g} [{s['ci'][0]:.3g}, {s['ci'][1]:.3g}], {verdict}")
    ax.set(xlabel="cells replaced (k)", ylabel=f"|Δ {data['metric']}|", xticks=ks)
    ax.set_title(f"deletion check of the saliency maps ({data['n_frames']} frames, {data['baseline']} baseline)",
                 fontsize=9)
    ax.legend(frameon=False, fontsize=6.5)
    fig.tight_layout()
    return data, fig, f"saliency_{data['metric'].replace(':', '')}"

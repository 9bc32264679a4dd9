"""`vlalens vocab`, `vlalens neurons`, `vlalens density`: value-vector analysis of the policy's
language model; `vlalens attribute`: neurons ranked by their effect on the actions, or (--by token) the
effect per layer and input token group (see core/analysis/)."""

from __future__ import annotations

import json


def _model_args(p) -> None:
    p.add_argument("--model", default=None, help="hub id or checkpoint dir (default: the embedded SmolVLA-135); "
                   "'smollm2' = the bare SmolLM2-135M-Instruct language model")
    p.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu)")
    p.add_argument("--no-final-norm", dest="final_norm", action="store_false",
                   help="project raw value vectors, without the final RMSNorm gain")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def register(sub) -> None:
    p = sub.add_parser("vocab", help="top tokens of one neuron's value vector")
    p.add_argument("--layer", type=int, required=True)
    p.add_argument("--neuron", type=int, required=True)
    p.add_argument("--sign", choices=["pos", "neg", "both"], default="both")
    p.add_argument("--top", type=int, default=20)
    _model_args(p)
    p.set_defaults(func=vocab)

    p = sub.add_parser("neurons", help="neurons whose top tokens match a concept's keywords")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--concept", help="a key of assets/keywords.yaml, e.g. fast")
    what.add_argument("--words", nargs="+", metavar="WORD",
                      help="a keyword set of your own instead, e.g. --words milk dairy (an object's name)")
    p.add_argument("--layers", default=None, help="inclusive layer range A-B (default: all)")
    p.add_argument("--top", type=int, default=10)
    _model_args(p)
    p.set_defaults(func=neurons)

    p = sub.add_parser("density", help="per-layer share of semantically coherent value vectors vs a null")
    p.add_argument("--null", type=int, default=512, help="random directions per layer for the null")
    p.add_argument("--seed", type=int, default=0)
    _model_args(p)
    p.set_defaults(func=density)

    p = sub.add_parser("attribute", help="rank neurons / SAE latents by their effect on an action metric "
                       "(attribution patching over a contrast pair)")
    p.add_argument("--metric", default="speed", help="action metric of the predicted chunk: speed, vertical, gripper or toward:OBJ "
                   "(the mean step towards scene object OBJ, e.g. toward:milk; needs rollout frames)")
    p.add_argument("--frames", type=int, default=64, help="frames to average over (default 64)")
    p.add_argument("--dataset", nargs="*", default=None,
                   help="LeRobot dataset dir(s) from `vlalens record-demos` (default: frames of the policy's own "
                        "rollouts on the embedded task)")
    p.add_argument("--synthetic", action="store_true",
                   help="synthetic frames instead of rollouts (fast; off-distribution)")
    p.add_argument("--contrast", nargs=2, metavar=("POS", "NEG"), default=None,
                   help="the pair: prefixes or {t} templates (default: the metric's own, core/analysis/contrasts.py: "
                   "speed 'quickly {t}' 'slowly {t}', vertical '{t}, lifting it high' '{t}, keeping it low', …)")
    p.add_argument("--by", choices=["neuron", "token"], default="neuron",
                   help="neuron: rank neurons / SAE latents; token: the attribution per layer and input token group "
                        "(image, each instruction word, state) at the residual stream")
    p.add_argument("--rank", choices=["attribution", "grad", "actdiff"], default="attribution",
                   help="attribution: |grad·Δact| (the contrast's effect through the neuron); grad: |Σ grad| "
                        "(effect per unit of an add steer); actdiff: |mean Δact| (seed A's eq. 1)")
    p.add_argument("--layers", default=None, help="A-B or a,b,c (default: the steerable VLM layers)")
    p.add_argument("--sae", nargs="?", const="", default=None,
                   help="also score the latents of this SAE (name or dir; bare --sae: the default SAE)")
    p.add_argument("--check", type=int, default=50, help="neurons in the attribution-vs-patching check (0: skip)")
    p.add_argument("--check-frames", type=int, default=3, help="frames the check patches on (the first ones)")
    p.add_argument("--top", type=int, default=30, help="rows printed (--out gets all)")
    p.add_argument("--seed", type=int, default=0, help="frame draw / rollout seed")
    p.add_argument("--noise-seed", type=int, default=0, help="frame i's denoising noise seed is this + i")
    p.add_argument("--out", default=None, help="write the full ranking and the check as JSON here")
    p.add_argument("--model", default=None, help="hub id or checkpoint dir (default: the embedded SmolVLA-135)")
    p.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu)")
    p.add_argument("--json", action="store_true", help="print JSON ({meta, rows, check}) instead of a table")
    p.set_defaults(func=attribute)


def language_weights(args):
    """The model's LanguageWeights. Loading chatter (lerobot prints to stdout) goes to stderr so that
    --json output stays parseable."""
    import contextlib
    import sys

    with contextlib.redirect_stdout(sys.stderr):
        return _load_weights(args)


def _load_weights(args):
    if args.model == "smollm2":  # the LM alone: no policy build, same text weights as the embedded VLA
        from core.models.embedded.smollm2 import load_smollm2
        from core.models.weights import from_causal_lm

        return from_causal_lm(*load_smollm2(args.device or "cpu"), name="smollm2-135m")
    from core.models import load_model

    return load_model(args.model, args.device).language_weights()


def vocab(args) -> int:
    from core.analysis.vocab import project_neuron

    weights = language_weights(args)
    res = project_neuron(weights, args.layer, args.neuron, k=args.top, final_norm=args.final_norm)
    sides = ["pos", "neg"] if args.sign == "both" else [args.sign]
    out = {"layer": args.layer, "neuron": args.neuron, "final_norm": args.final_norm} | {s: res[s] for s in sides}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"L{args.layer}:{args.neuron}  ({'with' if args.final_norm else 'without'} final-norm gain)")
    print("  ".join(f"{'rank':>4}  {s + ' token':<18} {'score':>7}" for s in sides))
    for r in range(args.top):
        print("  ".join(f"{r:>4}  {res[s][r]['token']!r:<18} {res[s][r]['score']:>7.3f}" for s in sides))
    return 0


def neurons(args) -> int:
    from core.analysis.concepts import concept_words, search
    from core.analysis.vocab import project_all

    from core.analysis.concepts import normalize

    if args.words:  # one concept of the user's own words, spelt as the keyword file spells them
        concept, keywords = "words", {"words": [normalize(w) for w in args.words]}
    else:
        concept, keywords = args.concept, None
    concept_words(concept, keywords)  # unknown concept: fail before loading anything
    proj = project_all(language_weights(args), final_norm=args.final_norm)
    hits = search(proj, concept, layers=args.layers, top=args.top, keywords=keywords)
    if args.json:
        print(json.dumps([h.to_json() for h in hits]))
        return 0
    print(f"concept {args.concept or ' '.join(args.words)!r}: score = sum over distinct keyword words in the top-30 of 1/(1+rank/10)")
    for h in hits:
        print(f"{str(h.neuron):<14} {h.score:6.3f}  [{', '.join(h.words)}]  {' '.join(repr(t) for t in h.tokens[:10])}")
    return 0


def density(args) -> int:
    from core.analysis.density import semantic_density

    rows = semantic_density(language_weights(args), final_norm=args.final_norm, n_null=args.null, seed=args.seed)
    if args.json:
        print(json.dumps(rows))
        return 0
    print("layer  lexical  (null)   embedding  (null)")
    for r in rows:
        print(f"{r['layer']:>5}  {r['lexical']:6.1%}  ({r['lexical_null']:5.1%})  "
              f"{r['embedding']:8.1%}  ({r['embedding_null']:5.1%})")
    return 0


def model_and_frames(args):
    """The model (--model, --device) and the frames (--frames, --dataset, --synthetic, --seed) of a command
    that analyses the policy's chunks on frames: attribute, saliency."""
    from core.analysis.attribution import log_stderr
    from core.experiments.frames import gather_frames
    from core.models import load_model

    model = load_model(args.model, args.device)
    frames = gather_frames(model, args.frames, dataset=args.dataset, seed=args.seed, synthetic=args.synthetic,
                           log=log_stderr)
    return model, frames


def attribute(args) -> int:
    """`vlalens attribute`: inputs checked before the model loads; chatter to stderr (clean --json)."""
    import contextlib
    import sys
    import time

    from core.analysis import attribution as A, patching as P

    if args.by == "token":
        return attribute_by_token(args)
    A.metric_fn(args.metric)
    for flag, v, lo in (("--frames", args.frames, 1), ("--check", args.check, 0),
                        ("--check-frames", args.check_frames, 1), ("--top", args.top, 0)):
        if v < lo:
            raise ValueError(f"{flag} {v}: expected an int >= {lo}")
    if args.check and args.check < 3:
        raise ValueError(f"--check {args.check}: expected 0 (skip) or >= 3 neurons")
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):
        model, frames = model_and_frames(args)
        layers = A.parse_layers(args.layers, model)
        t_frames = time.perf_counter() - t0
        df = A.attribute(model, args.metric, frames, contrast=args.contrast, rank=args.rank, layers=layers,
                         sae=args.sae, noise_seed=args.noise_seed, log=A.log_stderr)
        check = None
        if args.check and args.rank != "actdiff":
            sample = P.check_sample(df, args.check, seed=args.seed)
            check = P.patching_check(model, args.metric, frames[: args.check_frames], sample,
                                     contrast=tuple(df.attrs["contrast"]),
                                     noise_seed=args.noise_seed, log=A.log_stderr)
    meta = dict(df.attrs, frames_from=("dataset" if args.dataset else "synthetic" if args.synthetic else "rollouts"),
                datasets=args.dataset or [], frames_s=round(t_frames, 1), total_s=round(time.perf_counter() - t0, 1))
    rows = _attr_rows(df)
    if args.out:
        from pathlib import Path

        Path(args.out).write_text(json.dumps(dict(meta=meta, rows=rows, check=check)))
    shown = rows[: args.top] if args.top else rows
    if args.json:
        print(json.dumps(dict(meta=meta, rows=shown, check=check)))
        return 0
    lang = (f"; language effect {meta['metric_pos']:.4g} (+) vs {meta['metric_neg']:.4g} (-)"
            if meta.get("metric_pos") is not None else "")
    print(f"{args.metric} by {args.rank} over {meta['n_frames']} frames ({meta['frames_from']}), "
          f"contrast {meta['contrast']}{lang}")
    print(f"{'rank':>4}  {'ref':<16} {'score':>10} {'attribution':>12} {'grad':>10} {'act_diff':>9} {'sign ok':>7}")
    for k, r in enumerate(shown):
        print(f"{k:>4}  {r['ref']:<16} {r['score']:>10.3g} {_g(r['attribution']):>12} {_g(r['grad']):>10} "
              f"{r['act_diff']:>9.3g} {r['sign_agree']:>7.0%}")
    if check:
        print(f"attribution vs patching, {check['n_neurons']} neurons x {check['n_frames']} frames: "
              f"Pearson {check['pearson']:.3f}, Spearman {check['spearman']:.3f}, "
              f"sign agreement {check['sign_agreement']:.0%}")
    print(f"{meta['total_s']:.0f} s ({meta['frames_s']:.0f} s gathering frames)")
    return 0


def _g(v) -> str:
    return "-" if v is None or v != v else f"{v:.3g}"


def _attr_rows(df) -> list[dict]:
    """JSON rows: neuron rows carry `neuron`, SAE rows `feature`; NaN -> null."""
    out = []
    for r in df.to_dict("records"):
        row = dict(kind=r["kind"], layer=int(r["layer"]), sign=int(r["sign"]), score=float(r["score"]),
                   attribution=None if r["attribution"] != r["attribution"] else float(r["attribution"]),
                   grad=None if r["grad"] != r["grad"] else float(r["grad"]), act_diff=float(r["act_diff"]),
                   sign_agree=float(r["sign_agree"]), ref=r["ref"])
        key = "neuron" if r["kind"] == "neuron" else "feature"
        row[key] = int(r[key])
        out.append(row)
    return out


def attribute_by_token(args) -> int:
    """`vlalens attribute --by token`: the contrast's attribution per layer and token group."""
    import contextlib
    import sys
    import time
    from pathlib import Path

    from core.analysis import attribution as A, token_attribution as T

    A.metric_fn(args.metric)
    if args.frames < 1:
        raise ValueError(f"--frames {args.frames}: expected an int >= 1")
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):
        model, frames = model_and_frames(args)
        layers = A.parse_layers(args.layers, model)
        df = T.attribute_tokens(model, args.metric, frames, contrast=args.contrast, layers=layers,
                                noise_seed=args.noise_seed, log=A.log_stderr)
    kinds = T.by_kind(df)
    meta = dict(df.attrs, total_s=round(time.perf_counter() - t0, 1))
    rows = df.to_dict("records")
    if args.out:
        Path(args.out).write_text(json.dumps(dict(meta=meta, rows=rows, kinds=kinds.to_dict("records"))))
    if args.json:
        print(json.dumps(dict(meta=meta, kinds=kinds.to_dict("records"))))
        return 0
    print(f"{args.metric}: contrast {meta['contrast']} over {meta['n_frames']} frames; language effect "
          f"{meta['metric_pos']:.4g} (+) vs {meta['metric_neg']:.4g} (-); attribution at vlm.L{{l}}.resid_pre")
    wide = kinds.pivot(index="layer", columns="kind", values="attribution").fillna(0.0)
    cols = [c for c in ("text", "image", "state") if c in wide.columns]
    print(f"{'layer':>5} {'total':>9} " + " ".join(f"{c + ' %':>8}" for c in cols) + "  top word")
    totals = df.groupby("layer")["total"].first()  # over every valid token, summed on its own
    for layer, r in wide.iterrows():
        total = float(totals[layer])
        words = df[(df["layer"] == layer) & df["group"].str.startswith("word")]
        top = words.loc[words["attribution"].abs().idxmax(), "group"].split(":", 1)[1] if len(words) else "-"
        shares = " ".join(f"{(100 * r[c] / total if total else 0):>8.1f}" for c in cols)
        print(f"{layer:>5} {total:>9.4g} {shares}  {top}")
    print(f"{T.headline(kinds, args.metric)}; {meta['total_s']:.0f} s")
    return 0

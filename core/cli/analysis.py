"""`vlalens vocab`, `vlalens neurons`, `vlalens density`: value-vector analysis of the policy's
language model (see core/analysis/)."""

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
    p.add_argument("--concept", required=True, help="a key of assets/keywords.yaml, e.g. fast")
    p.add_argument("--layers", default=None, help="inclusive layer range A-B (default: all)")
    p.add_argument("--top", type=int, default=10)
    _model_args(p)
    p.set_defaults(func=neurons)

    p = sub.add_parser("density", help="per-layer share of semantically coherent value vectors vs a null")
    p.add_argument("--null", type=int, default=512, help="random directions per layer for the null")
    p.add_argument("--seed", type=int, default=0)
    _model_args(p)
    p.set_defaults(func=density)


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

    concept_words(args.concept)  # unknown concept: fail before loading anything
    proj = project_all(language_weights(args), final_norm=args.final_norm)
    hits = search(proj, args.concept, layers=args.layers, top=args.top)
    if args.json:
        print(json.dumps([h.to_json() for h in hits]))
        return 0
    print(f"concept {args.concept!r}: score = sum over distinct keyword words in the top-30 of 1/(1+rank/10)")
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

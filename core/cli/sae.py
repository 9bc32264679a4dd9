"""`vlalens sae ...`: train an SAE on the policy's residual stream, build contrastive pairs and
steering vectors, and measure co-activation (seed A: the SAE steering study of a Magma-style VLA).
Heavy imports live inside the command functions."""

from __future__ import annotations

import json
import sys
import time


def _emit(args, data: dict, text: str) -> None:
    print(json.dumps(data, indent=1, default=str) if args.json else text)


def cmd_train(args) -> int:
    import torch

    from core.models.hooks import hook_name
    from core.sae.saes import save_sae, user_dir
    from core.sae.train import evaluate, train_topk

    hook = hook_name("vlm", args.layer, args.where)
    if args.acts and _exists(args.acts):
        data = torch.load(args.acts)
        if data["hook_name"] != hook:
            raise ValueError(f"{args.acts} holds {data['hook_name']} activations, not {hook}")
    else:
        from core.models import load_model
        from core.sae.collect import training_set, training_set_from_datasets

        model = load_model(args.model)
        model.check_hook(hook)
        log = lambda m: print(m, file=sys.stderr)  # noqa: E731
        if args.dataset:
            if not args.held_out_dataset:
                raise ValueError("--dataset needs --held-out-dataset (held-out rows come from other episodes)")
            data = training_set_from_datasets(model, args.layer, args.dataset, args.held_out_dataset,
                                              where=args.where, log=log)
        else:
            data = training_set(model, args.layer, args.n_obs, args.held_out_obs, lm_texts=args.lm_texts,
                                seed=args.seed, where=args.where, log=log)
        if args.acts:
            torch.save(data, args.acts)
    from core.sae.train import drop_outliers

    # A few attention-sink tokens per prefix carry ~94 % of the residual variance at L16 in one
    # dimension (massive activations); left in, they decide the loss and the explained variance.
    train, n_drop = drop_outliers(data["train"], args.max_norm_ratio)
    held, _ = drop_outliers(data["held_out"], args.max_norm_ratio)
    data = dict(data, train=train, held_all=data["held_out"], held_out=held)
    samples = args.samples or 2 * len(data["train"])
    sae, stats = train_topk(data["train"], d_sae=args.d_sae, k=args.k, total_samples=samples, batch=args.batch,
                            lr=args.lr, seed=args.seed, hook_name=hook, model_name=args.model or "embedded",
                            progress=not args.json)
    metrics = evaluate(sae, data["held_out"])
    metrics["explained_variance_all_rows"] = evaluate(sae, data["held_all"])["explained_variance"]
    metrics["dropped_outlier_rows"] = n_drop
    # A dated default name: a retrained SAE never overwrites an earlier one (nor shares the shipped one's name).
    out = args.out or str(user_dir() / f"{args.model or 'smolvla135'}-L{args.layer}-topk{args.d_sae}-"
                                       f"{time.strftime('%Y%m%d-%H%M%S')}")
    save_sae(sae, out, dtype=args.dtype, held_out=metrics, train_rows=len(data["train"]), **stats)
    res = dict(out=out, hook_name=hook, train_rows=len(data["train"]), held_out_rows=len(data["held_out"]), **stats, **metrics)
    _emit(args, res, f"saved {out}: explained variance {metrics['explained_variance']:.3f}, L0 {metrics['l0']:.1f}, "
                     f"dead {metrics['dead_fraction']:.1%} (held-out {metrics['n_eval']} rows; {stats['wall_s']} s)")
    return 0


def _exists(p: str) -> bool:
    from pathlib import Path

    return Path(p).exists()


def _recorded(args) -> list[dict] | None:
    """`--n` recorded frames (shuffled with --seed) from --dataset, or None without one."""
    if not args.dataset:
        return None
    import random

    from core.sae.collect import dataset_observations

    observations = dataset_observations(args.dataset)
    random.Random(args.seed).shuffle(observations)
    return observations[: args.n]


def _pair_latents(args):
    from core.models import load_model
    from core.models.hooks import hook_name
    from core.sae.pairs import prompt_pair_latents, prompt_pairs
    from core.sae.saes import check_width, hook_name_of, load_sae

    model = load_model(args.model)
    sae = load_sae(args.sae or None, layer=args.layer)
    hook = hook_name_of(sae) or hook_name("vlm", args.layer, "resid_post")
    model.check_hook(hook)
    check_width(sae, model.info.d_model, hook)
    observations = _recorded(args)
    bases = [o["task"] for o in observations] if observations else None
    pairs = prompt_pairs(args.axis, n=args.n, seed=args.seed, bases=bases)
    zp, zn = prompt_pair_latents(model, sae, pairs, hook, pos=args.pos, seed=args.seed,
                                 observations=observations)
    return dict(z_pos=zp, z_neg=zn, pairs=pairs, axis=args.axis, layer=args.layer, sae=sae.source, hook_name=hook,
                datasets=[str(d) for d in args.dataset or []])


def cmd_pairs(args) -> int:
    import torch

    data = _pair_latents(args)
    torch.save(data, args.out)
    active = ((data["z_pos"] > 0) | (data["z_neg"] > 0)).float().sum(1).mean()
    _emit(args, dict(out=args.out, n=len(data["pairs"]), axis=args.axis, sae=data["sae"], mean_active=float(active)),
          f"saved {len(data['pairs'])} {args.axis} prompt pairs' latents to {args.out} (SAE {data['sae']})")
    return 0


def cmd_vector(args) -> int:
    import torch

    from core.sae.vector import save_vector, steering_vector

    data = torch.load(args.pairs) if args.pairs else _pair_latents(args)
    vec = steering_vector(data["z_pos"], data["z_neg"], min_freq=args.min_freq, max_both=args.max_both,
                          layer=data["layer"], sae=data["sae"], axis=data["axis"], hook_name=data["hook_name"])
    path = save_vector(vec, args.out or args.name or data["axis"])
    rows = vec.table[: args.top]
    lines = [f"saved {path} ({vec.meta['n_kept']} features kept of {len(vec.v)}; {vec.meta['pairs']} pairs)",
             f"{'feature':>8} {'delta':>8} {'freq':>6} {'both':>6}  kept"]
    lines += [f"{r['feature']:>8} {r['delta']:>8.3f} {r['freq']:>6.2f} {r['both']:>6.2f}  {r['kept'] or r['reason']}" for r in rows]
    _emit(args, dict(path=str(path), meta=vec.meta, table=rows), "\n".join(lines))
    return 0


def cmd_coact(args) -> int:
    import torch

    from core.models import load_model
    from core.sae.coactivation import (coactivation_figure, coactivation_table, disentangle_report, intended_features,
                                       intended_of)
    from core.sae.collect import instructions, observations_for, policy_residuals
    from core.steering.spec import parse_spec

    steers = [s for s in parse_spec(args.spec) if s.kind in ("sae", "random_vector")]
    if len(steers) != 1:
        raise ValueError(f"--spec must hold exactly one sae: or random-vector: steer, got {args.spec!r}")
    model = load_model(args.model)
    (hook, edit), = steers[0].hooks(model, record=True)
    obs = _recorded(args) or observations_for(model, instructions(args.n, args.seed), seed=args.seed)
    with model.hooks([(hook, edit)]):
        for o in obs:
            model.run_prefix(o)
    z = torch.cat([r["z"] for r in edit.records])
    z_edit = torch.cat([r["z_edit"] for r in edit.records])
    v = edit.vector if edit.vector is not None else torch.zeros(edit.sae.cfg.d_sae).index_fill_(0, edit.features, 1.0)
    # the dashboard's rule (a random-vector control: the features of its own draw)
    intended = intended_features(steers) if steers[0].kind == "sae" else intended_of(v)
    df = coactivation_table(z_edit, z, intended, top=args.top)
    res = dict(spec=args.spec, hook=hook, rows=len(z), intended=intended, table=df.to_dict("records"))
    if args.disentangle:
        resid = policy_residuals(model, obs, hook, pos="last")
        rep = disentangle_report(edit.sae, resid, v, steers[0].alpha, k=args.disentangle)
        rep.pop("vector")
        res["disentangle"] = rep
    if args.html:
        coactivation_figure(df).write_html(args.html, include_plotlyjs=True)
    text = df.to_string(index=False)
    if "disentangle" in res:
        d = res["disentangle"]
        text += (f"\nco-activation mass {d['mass_before']:.3f} -> {d['mass_after']:.3f} ({d['reduction']:.0%} less) "
                 f"at equal target effect {d['effect']:.3f}/{d['effect_after']:.3f}; removed {d['removed']}")
    _emit(args, res, text)
    return 0


def cmd_list(args) -> int:
    from core.sae.saes import list_saes

    saes = list_saes()
    _emit(args, dict(saes=saes), "\n".join(f"{s['name']:<32} {s['hook_name']:<20} d_in {s['d_in']} d_sae {s['d_sae']}" for s in saes) or "no SAEs")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("sae", help="SAE latent steering: train SAEs, contrastive pairs, steering vectors")
    sub = p.add_subparsers(dest="sae_command", metavar="SAE_COMMAND", required=True)

    def common(q, layer=True):
        q.add_argument("--model", default=None, help="model name or dir (default: embedded SmolVLA-135)")
        if layer:
            q.add_argument("--layer", type=int, default=16, help="VLM layer (default 16)")
        q.add_argument("--seed", type=int, default=0)
        q.add_argument("--json", action="store_true", help="machine-readable output")

    t = sub.add_parser("train", help="collect residuals of the policy and train a TopK SAE (SAE Lens format)")
    common(t)
    t.add_argument("--where", choices=["resid_post", "resid_pre"], default="resid_post")
    t.add_argument("--n-obs", type=int, default=2400, help="synthetic observations for training rows")
    t.add_argument("--held-out-obs", type=int, default=160, help="separate observations for the held-out score")
    t.add_argument("--lm-texts", type=int, default=0, help="extra SmolLM2 texts as training filler")
    t.add_argument("--max-norm-ratio", type=float, default=5.0,
                   help="drop rows with norm above this x median (attention sinks); 0 keeps all")
    t.add_argument("--d-sae", type=int, default=4096)
    t.add_argument("--k", type=int, default=32)
    t.add_argument("--samples", type=int, default=0, help="training samples (default: 2 epochs)")
    t.add_argument("--batch", type=int, default=1024)
    t.add_argument("--lr", type=float, default=4e-4)
    t.add_argument("--dtype", default=None, help="save weights as float16/bfloat16 to halve the file")
    t.add_argument("--acts", default="", help="cache file for the collected activations (reused when present)")
    t.add_argument("--dataset", nargs="*", default=None,
                   help="recorded LeRobotDatasets (e.g. from `vlalens record-demos`): train on real observations")
    t.add_argument("--held-out-dataset", nargs="*", default=None, help="datasets for the held-out score")
    t.add_argument("--out", default="", help="output dir (default: user cache dir)")
    t.set_defaults(func=cmd_train)

    def pair_args(q):
        common(q)
        q.add_argument("--axis", default="open_close", help="open_close | fast_slow | high_low")
        q.add_argument("--sae", default="", help="SAE dir or name (default: the shipped SAE for --layer)")
        q.add_argument("--n", type=int, default=48, help="number of prompt pairs")
        q.add_argument("--pos", choices=["last", "mean"], default="last",
                       help="latents at the last token or their mean over the tokens")
        q.add_argument("--dataset", nargs="*", default=None,
                       help="pair members share recorded frames (real scene and state; base task = the frame's "
                            "own instruction) instead of synthetic observations")

    q = sub.add_parser("pairs", help="record SAE latents of contrastive prompt pairs")
    pair_args(q)
    q.add_argument("--out", required=True, help="output .pt file")
    q.set_defaults(func=cmd_pairs)

    v = sub.add_parser("vector", help="steering vector (seed A eq. 1) from pairs; prints the ranked feature table")
    pair_args(v)
    v.add_argument("--pairs", default="", help="a file from `vlalens sae pairs` (else pairs are built now)")
    v.add_argument("--min-freq", type=float, default=0.05, help="drop features active in fewer inputs than this")
    v.add_argument("--max-both", type=float, default=0.5, help="drop features active in both members of more pairs")
    v.add_argument("--name", default="", help="vector name (saved in the user vector dir)")
    v.add_argument("--out", default="", help="explicit .safetensors path")
    v.add_argument("--top", type=int, default=15)
    v.set_defaults(func=cmd_vector)

    c = sub.add_parser("coact", help="co-activation of an SAE steer (seed A Fig. 4), optionally disentangled")
    common(c, layer=False)
    c.add_argument("--spec", required=True, help="an sae: steer, e.g. sae:L16:v=open_close@4, or a random-vector: control, e.g. random-vector:L16:~open_close@4#0")
    c.add_argument("--n", type=int, default=16, help="observations")
    c.add_argument("--dataset", nargs="*", default=None,
                   help="use recorded frames (real scenes and instructions) instead of synthetic observations")
    c.add_argument("--top", type=int, default=20)
    c.add_argument("--disentangle", type=int, default=0, metavar="K", help="project out the top-K inadvertent features")
    c.add_argument("--html", default="", help="write the bar chart to this HTML file")
    c.set_defaults(func=cmd_coact)

    ls = sub.add_parser("list", help="SAEs shipped and trained")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_list)

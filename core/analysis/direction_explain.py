"""What a residual direction (core/analysis/directions.py) is: its logit-lens tokens, the value vectors and
a concept's neurons along it, and the SAE decoder features closest to it (`vlalens direction explain`, the
dashboard's Direction tab)."""

from __future__ import annotations

from core.analysis.directions import Direction, check_fits
from core.files import LoadError
from core.models.hooks import hook_name


def explain(model, d: Direction, layer: int, k: int = 10, concept: str | None = None, sae: str | None = "") -> dict:
    """What the direction at `layer` is: its logit-lens tokens (both signs, final-norm gain applied), the
    value vectors most aligned with it (cosine, every layer), the cosine of a concept's neurons (e.g. the
    keyword 'fast' neurons, with their signs) and, if an SAE reads this residual, its closest decoder
    features. A random direction's cosine with any fixed vector has sd 1/√d_model (`cos_null_sd`)."""
    from core.analysis.vocab import token_strings

    v = check_fits(d, model, layer).float()
    w = model.language_weights()
    strings = token_strings(w)
    u = w.unembed.detach().float() * w.final_norm.detach().float()[None]
    logits = u @ v
    lens = {}
    for side, largest in (("pos", True), ("neg", False)):
        vals, ids = logits.topk(k, largest=largest)
        lens[side] = [dict(token=strings[i], id=int(i), score=float(s)) for s, i in zip(vals, ids)]
    unit = v / v.norm()
    cos_rows = []
    for l, down in enumerate(w.down_proj):
        wd = down.detach().float()
        c = (unit @ wd) / wd.norm(dim=0).clamp_min(1e-12)
        top = c.abs().topk(min(k, len(c)))
        cos_rows += [dict(neuron=f"L{l}:{int(i)}", cos=float(c[i])) for i in top.indices]
    cos_rows = sorted(cos_rows, key=lambda r: -abs(r["cos"]))[:k]
    out = dict(direction=d.name, layer=layer, hook=hook_name("vlm", layer, d.hook), norm=float(v.norm()),
               logit_lens=lens, top_neurons=cos_rows, cos_null_sd=1 / model.info.d_model ** 0.5)
    if concept:
        out["concept"] = dict(name=concept, neurons=_concept_cos(model, w, unit, concept))
    out["sae"] = _sae_features(model, d, k, sae) if sae is not None else None
    return out


def _concept_cos(model, w, unit, concept: str, n: int = 5) -> list[dict]:
    """cos(v, sign · value vector) of the concept's top-n signed neurons (what `concept:NAME/n` clamps)."""
    from core.analysis.concepts import cluster
    from core.analysis.vocab import project_all

    steerable = model.info.steerable_vlm_layers  # the neurons `concept:NAME/n` clamps
    refs = cluster(project_all(model.language_weights(), final_norm=True, progress=False), concept, k=n,
                   layers=(steerable[0], steerable[-1]))
    rows = []
    for r in refs:
        col = w.down_proj[r.layer][:, r.index].detach().float()
        rows.append(dict(neuron=str(r), cos=float(r.sign * unit @ col / col.norm())))
    return rows


def _sae_features(model, d: Direction, k: int, sae: str) -> dict | None:
    """The SAE's decoder features closest to the direction at the residual the SAE reads (resid_post of l
    is resid_pre of l + 1), or None when no SAE reads a layer the direction holds."""
    from core.sae.saes import hook_name_of, load_sae

    try:
        s = load_sae(sae or None)
    except (FileNotFoundError, LoadError):
        return None
    hook = hook_name_of(s)
    if not hook:
        return None
    _, layer, kind = hook.split(".")
    layer = int(layer[1:]) + (1 if kind == "resid_post" else 0)  # as a resid_pre layer
    if layer not in d.vectors or s.cfg.d_in != d.vectors[layer].shape[0]:
        return None
    v = d.vectors[layer].float()
    wd = s.W_dec.detach().float()
    c = (wd @ (v / v.norm())) / wd.norm(dim=1).clamp_min(1e-12)
    top = c.abs().topk(min(k, len(c)))
    return dict(sae=getattr(s, "source", ""), hook=hook, direction_layer=layer,
                features=[dict(feature=int(i), cos=float(c[i])) for i in top.indices],
                cos_null_sd=1 / wd.shape[1] ** 0.5)

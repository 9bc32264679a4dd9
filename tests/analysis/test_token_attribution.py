"""Token-type attribution's layer total against quantities computed without it: the metric moved along the
straight path from the "−" to the "+" residual at layer 0 (whose end is the "+" run), and a prefix whose image
tokens do not split evenly by camera."""

import dataclasses

import numpy as np
import torch

from core.analysis.attribution import metric_fn, prefix_acts, task_of, with_task
from core.analysis.contrasts import contrast_prompts
from core.analysis.token_attribution import attribute_tokens
from core.models.hooks import chunk_noise, hook_name

CONTRAST = ("quickly {t}", "slowly {t}")


def test_layer0_total_is_the_metric_slope_from_minus_to_plus(tiny_model):
    """At layer 0's input only the embeddings differ, so moving every token's residual the fraction ε of the way
    from "−" to "+" ends (ε = 1) at the "+" run, m(+) − m(−) in all, and starts with slope Σ_t a[0, t]: the total
    over every valid token. The slope is read by central differences (first order alone is a third of
    m(+) − m(−) here, half on the embedded policy: docs/results/inputs.md)."""
    from core.experiments.frames import gather_frames

    m = tiny_model
    obs = gather_frames(m, 1, synthetic=True)[0]
    df = attribute_tokens(m, "speed", [obs], contrast=CONTRAST, layers=[0])
    total, a = float(df["total"].iloc[0]), df.attrs
    np.testing.assert_allclose(df["attribution"].sum(), total, rtol=1e-6)  # the groups cover every token

    name, fn = hook_name("vlm", 0, "resid_pre"), metric_fn("speed")
    p_text, n_text = contrast_prompts(task_of(obs), CONTRAST)
    r_pos, r_neg = (prefix_acts(m, with_task(obs, t), [name])[0][name] for t in (p_text, n_text))

    def metric_at(eps):
        path = (r_neg + eps * (r_pos - r_neg))[None]
        with torch.no_grad(), m.hooks([(name, lambda act, ctx: path.to(act.dtype))]):
            return float(fn(m.action_chunk(with_task(obs, n_text), chunk_noise(m, 0))))

    np.testing.assert_allclose([metric_at(0.0), metric_at(1.0)], [a["metric_neg"], a["metric_pos"]], rtol=1e-5)
    eps = 0.05  # small enough for the curvature, large enough for float32 (the metric is ~1, its slope ~1e-4)
    slope = (metric_at(eps) - metric_at(-eps)) / (2 * eps)
    assert total != 0 and np.sign(total) == np.sign(a["metric_pos"] - a["metric_neg"])
    np.testing.assert_allclose(total, slope, rtol=0.05)


def test_image_tokens_left_over_by_the_camera_split_are_counted():
    """16 image tokens read as 3 cameras split 5/5/5 with one over (a model's extra image token): that one is
    "image:rest", and the groups hold every prefix token exactly once."""
    from core.models.llama_vla import tiny_llama_vla

    m = tiny_llama_vla(hidden=64, layers=2, image_size=64, seed=1)
    m.info = dataclasses.replace(m.info, cameras=tuple(f"observation.images.cam{k}" for k in range(3)))
    df = attribute_tokens(m, lambda chunk: chunk[..., 0].mean() * 100, [m.example_observation(seed=0)],
                          contrast=("fast {t}", "slow {t}"))
    n_prefix = m.prefix_layout()["text"].stop  # one unpadded prompt: every position is valid
    for _, rows in df.groupby("layer"):
        sizes = rows.set_index("group")["n_tokens"]
        assert sizes.sum() == n_prefix
        assert sizes[["image:cam0", "image:cam1", "image:cam2"]].tolist() == [5, 5, 5] and sizes["image:rest"] == 1
        np.testing.assert_allclose(rows["attribution"].sum(), rows["total"].iloc[0], rtol=1e-6, atol=1e-12)

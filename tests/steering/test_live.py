"""LiveSteers, the steers of a running rollout: a spec re-read at chunk starts, and analysis passes that leave
the rollout's records alone."""

import pytest
import torch


@pytest.fixture(scope="module")
def tiny_llama():
    from core.models.llama_vla import tiny_llama_vla

    return tiny_llama_vla(hidden=64, layers=4)


@pytest.fixture(scope="module")
def tiny_sae_dir(tmp_path_factory, tiny_llama):
    from sae_lens.saes.topk_sae import TopKSAE, TopKSAEConfig

    torch.manual_seed(0)
    cfg = TopKSAEConfig(d_in=tiny_llama.info.d_model, d_sae=128, k=8)
    cfg.metadata.hook_name = "vlm.L1.resid_post"
    path = tmp_path_factory.mktemp("sae") / "tiny-L1"
    TopKSAE(cfg).eval().save_model(path)
    return path


def test_a_saliency_map_inside_a_rollout_leaves_its_records_alone(tiny_llama, tiny_sae_dir):
    """The live overlay's occlusion passes run on the steered model, but inside `quiet(step)` they record no
    latents (the co-activation bars stay the rollout's), count no fires (`hooks_fired` stays the rollout's),
    and a `steps=` window holds at the rollout's step (a map at step 5 does not apply a steps=0-2 clamp)."""
    from core.analysis.saliency import frame_saliency
    from core.steering.live import LiveSteers

    m = tiny_llama
    obs = m.example_observation("open the gripper and put the bowl on the plate")
    live = LiveSteers(m, f"sae:L1:F3@8[sae={tiny_sae_dir}];clamp:L2:5@9[steps=0-2]", record=True)
    live.prepare()
    m.reset()
    m.reset_counts()
    try:
        live.at_chunk(5, [], [])
        m.select_action(obs, step=5)
        z, z_base = live.latents()
        fired = m.fired()
        assert len(z) > 0 and fired["vlm.L1.resid_post"] > 0
        with live.quiet(5), m.run_with_cache(["vlm.L2.mlp.act"]) as cache:
            frame_saliency(m, obs, "action:0", ["occlusion"])
        assert cache["vlm.L2.mlp.act"], "the map ran no pass through layer 2"
        assert not any(torch.all(a[..., 5] == 9) for a in cache["vlm.L2.mlp.act"]), "the window was ignored"
        z_after, _ = live.latents()
        assert torch.equal(z_after, z) and m.fired() == fired and m.control_step == 5
        with m.run_with_cache(["vlm.L2.mlp.act"]) as inside:  # the window does act at a step inside it
            m.run_prefix(obs, step=1)
        assert all(torch.all(a[..., 5] == 9) for a in inside["vlm.L2.mlp.act"])
    finally:
        live.close()
    assert not m._hooks  # every hook off after close

"""Dashboard panels on a real viser server (no browser): what they show when the spec changes under them."""

import pytest
import torch

from app.headless import free_port


@pytest.fixture
def gui():
    import viser

    server = viser.ViserServer(port=free_port(), verbose=False)
    yield server.gui
    server.stop()


def test_coactivation_bars_marked_stale_then_cleared_when_the_spec_changes(gui):
    from app.panels.coactivation import CoactivationPanel

    panel = CoactivationPanel(gui)
    torch.manual_seed(0)
    z_base = torch.rand(6, 32)
    z = z_base.clone()
    z[:, 3] += 2.0  # the intended feature
    z[:, 7] -= 0.5  # an inadvertent one
    panel.update((z, z_base), [3], "sae:L16:F3@8")
    fresh = panel.out.content
    assert "F3 ✓" in fresh and "F7" in fresh and "stale" not in fresh
    panel.spec_changed("sae:L16:F3@8")  # the spec that ran: unchanged
    assert panel.out.content == fresh
    panel.spec_changed("sae:L16:F3@9")  # another SAE spec: kept, but marked as the old spec's
    assert "stale" in panel.out.content and "sae:L16:F3@8" in panel.out.content and "F3 ✓" in panel.out.content
    panel.spec_changed("clamp:L25:1187-@5")  # no SAE steer: nothing of the old run left
    assert "no SAE steer" in panel.out.content and "✓" not in panel.out.content
    assert list(panel.picks.options) == ["–"]
    panel.spec_changed("sae:L16:F3@8")  # cleared stays cleared until a run records new latents
    assert "✓" not in panel.out.content
    panel.update((z, z_base), [3], "sae:L16:F3@8")
    assert panel.out.content == fresh


def test_effect_header_shows_the_filled_in_contrast(gui):
    import pandas as pd

    from app.panels.effect import EffectPanel

    panel = EffectPanel(gui)
    df = pd.DataFrame(dict(kind=["neuron"], layer=[25], neuron=[1187], sign=[-1], score=[0.5], ref=["L25:1187-"]))
    df.attrs.update(metric="speed", contrast=["quickly {t}", "slowly {t}"], metric_pos=0.788, metric_neg=0.5,
                    prompts=["quickly pick up the soup", "slowly pick up the soup"])
    panel.show(df)
    assert "“quickly pick up the soup” +0.788 vs “slowly pick up the soup” +0.500" in panel.out.content
    assert "{t}" not in panel.out.content and "L25:1187-" in panel.out.content


def test_effect_scan_shows_layers_and_adds_the_best_layers_direction(gui, tiny_model, tmp_path):
    from app.panels.effect import SCAN_RANDOM, EffectPanel, direction_for
    from core.analysis.direction_scan import scan
    from core.analysis.directions import Direction, save_direction
    from core.experiments.frames import gather_frames

    assert direction_for("speed") == "fast_slow"  # the shipped direction
    added = []
    panel = EffectPanel(gui, on_add=added.append)
    panel.metric.value = "gripper"  # nothing built for it: the panel says how to build one
    panel.scan()
    assert "no saved direction for gripper" in panel.scan_out.content and panel.add_best.disabled

    g = torch.Generator().manual_seed(0)
    d = Direction({l: torch.randn(tiny_model.info.d_model, generator=g) for l in tiny_model.info.steerable_vlm_layers})
    d.name = str(save_direction(d, tmp_path / "tiny.safetensors"))
    df = scan(tiny_model, d, gather_frames(tiny_model, 1, synthetic=True), alphas=(-5, 5), n_random=SCAN_RANDOM,
              positions="text")
    panel.show_scan(df)
    text = panel.scan_out.content
    assert SCAN_RANDOM >= 10 and f"against {SCAN_RANDOM} random directions (iso)" in text
    assert all(f"L{l}" in text for l in df["layer"].unique()) and "their spread, not a test" in text
    assert f"rank p = {df.attrs['best_p']:.2f} among the random directions' own best layers" in text
    assert "(smallest possible 0.09)" in text and not panel.add_best.disabled

    # The best layer of a table whose answer is known by hand: mean z·sign(α) is 3.0, 3.5 and 0 at L0, L1, L2,
    # so L1 — not L0 (the largest |z|, the wrong way at +α) nor L2 (the largest z at +α, the same at -α).
    hand = df.copy()
    hand["z"] = hand["layer"].map({0: -8.0, 1: -3.0, 2: 6.0}) * (hand["alpha"] < 0) + \
        hand["layer"].map({0: -2.0, 1: 4.0, 2: 6.0}) * (hand["alpha"] > 0)
    panel.show_scan(hand)
    assert "best L1," in panel.scan_out.content
    panel.add_best_direction()
    assert added == [f"dir:L1:v={d.name}@5[pos=text]"]


def test_effect_token_split_draws_a_stacked_bar_per_layer(gui, tiny_model):
    from app.panels.effect import EffectPanel
    from core.analysis.token_attribution import attribute_tokens, by_kind
    from core.experiments.frames import gather_frames

    panel = EffectPanel(gui)
    obs = gather_frames(tiny_model, 1, synthetic=True)[0]
    obs["task"] = ["pick up the soup"]
    df = attribute_tokens(tiny_model, "speed", [obs])
    panel.show_tokens(df)
    text = panel.tokens_out.content
    kinds = by_kind(df)
    top = kinds.assign(m=kinds["attribution"].abs()).groupby("kind")["m"].sum().idxmax()
    assert f"through {top} tokens" in text and "90 % of it in layers" in text
    for layer, g in kinds.groupby("layer"):  # one row per layer with its signed total
        assert f"<span>L{layer}</span>" in text and f"{g['attribution'].sum():+.3f}" in text
    assert text.count("title='text ") == df["layer"].nunique()  # a text segment in every layer's bar


def test_a_first_use_apply_shows_its_progress_and_locks_the_spec_box(gui, tiny_model, tmp_path, monkeypatch):
    """A concept's first use projects every value vector (94 s for the embedded model on a fresh AVX2 box):
    meanwhile the spec box and its button are disabled (text typed then cannot mix with the spec being
    applied), a line under the box names the build and how far it is, and a second apply is refused
    without touching the steering. After it the box holds the applied spec and the line is empty."""
    import core.steering.kinds.concept as concept
    from app.controls import Controls
    from core.progress import listen
    from core.steering.apply import check_spec

    monkeypatch.setenv("VLALENS_CACHE", str(tmp_path))  # a cold cache: the projection is built in this test
    monkeypatch.setattr(concept, "_RESOLVED", {})  # and no concept look-up remembered from another test
    c = Controls(gui, tiny_model.info.n_vlm_layers, "libero_object", 0, 0, 0, 10,
                 check=lambda spec: check_spec(tiny_model, spec))
    during, second = [], []

    def spy(what, done, total):
        during.append((c.spec.disabled, c.apply_spec.disabled, c.working.content))
        if not second:
            second.append((c.load_spec("clamp:L1:3@5"), c.error.content, c.current_spec()))

    with listen(spy):
        assert c.load_spec("concept:fast/1@5")
    n_layers = tiny_model.info.n_vlm_layers
    assert len(during) == n_layers + 1  # 0/n, then one report per layer
    assert all(spec_off and button_off for spec_off, button_off, _ in during)
    assert "vocabulary projection" in during[-1][2] and f"{n_layers}/{n_layers}" in during[-1][2]
    refused, said, steering = second[0]
    assert not refused and "another spec is still being applied" in said and steering == "none"
    assert c.spec.value == c.current_spec() == "concept:fast/1@5"
    assert not c.spec.disabled and not c.apply_spec.disabled and "applying" not in c.working.content


def test_metrics_controller_line_names_the_reference(gui, tiny_model):
    """The live metrics' controller line: a fixed ref= target in mm/step, a twin target as a ratio to the
    chunk's unsteered twin."""
    import numpy as np

    from app.panels.metrics import MetricsPanel
    from core.steering.spec import parse_spec

    panel = MetricsPanel(gui)
    rec = dict(step=0, eef_x=0.0, eef_y=0.0, eef_z=0.1, gripper_open=0.04, gripper_cmd=-1.0, success_so_far=False)
    fixed, twin = (parse_spec(s)[0] for s in ("target:1.5(add:L1:5@0)[ref=4]", "target:0.5(add:L1:5@2)"))
    for c in (fixed, twin):
        c.hooks(tiny_model)
        c.on_chunk(0, [np.zeros(3)] * 5, [np.array([0.4, 0, 0, 0, 0, 0, -1])] * 4)
    twin.state.twin_xyz = np.tile([1.0, 0, 0], (4, 1))
    fixed.on_chunk(4, [np.zeros(3)] * 5, None)
    twin.on_chunk(4, [np.zeros(3)] * 5, [np.array([0.4, 0, 0, 0, 0, 0, -1])] * 4)
    panel.add(rec, force=True, controller=fixed)
    assert "target 1.5× = 6.00 mm/step · α +10.0 · last chunk 0.00 mm/step" in panel.summary.content
    panel.add(rec, force=True, controller=twin)
    assert "target 0.5× of its unsteered twin · α " in panel.summary.content
    assert "last chunk 0.40× its twin" in panel.summary.content
    twin.state.twin_xyz = np.zeros((4, 3))  # the policy itself stands: the controller holds α
    twin.on_chunk(8, [np.zeros(3)] * 9, [np.array([0.4, 0, 0, 0, 0, 0, -1])] * 8)
    panel.add(rec, force=True, controller=twin)
    assert "last chunk its twin stood (α held)" in panel.summary.content

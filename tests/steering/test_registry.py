"""The steer registry: kinds are found by name, an unknown one names the known ones, and a new kind
registered from outside core/steering works everywhere a built-in one does (parse, format, hooks on a
real model, the sweep loader) without touching any other module."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import ClassVar

import pytest
import torch

from core.steering import apply_steers, register_steer, steer_kinds
from core.steering.grammar import format_alpha, parse_alpha, parse_int, split_alpha
from core.steering.registry import Steer, unregister_steer
from core.steering.spec import SpecError, format_spec, parse_spec


def test_built_in_kinds_are_registered():
    assert set(steer_kinds()) == {"neuron", "random", "prompt", "sae", "concept", "random_vector",
                                  "direction", "random_direction", "target", "blank"}


def test_unknown_kind_lists_the_kinds():
    with pytest.raises(SpecError, match=r"steer kind 'scale'.*expected one of blank, clamp, add, concept, dir, prompt, random, random-dir, sae"):
        parse_spec("scale:L1@2")


def test_a_taken_word_cannot_be_registered_twice():
    @dataclass(frozen=True)
    class Clash(Steer):
        alpha: float
        kind: ClassVar[str] = "clash"
        words: ClassVar[tuple[str, ...]] = ("clamp",)
        example: ClassVar[str] = "clamp:x@1"

        @classmethod
        def parse(cls, word, body, text):
            return cls(1.0)

        def format(self):
            return "clamp:x@1"

    with pytest.raises(ValueError, match="'clamp' is already registered"):
        register_steer(Clash)
    assert steer_kinds()["neuron"].__name__ == "NeuronSteer"


@dataclass(frozen=True)
class ScaleSteer(Steer):
    """Toy kind: multiply a whole VLM layer's MLP activation by alpha (`scale:L1@2`)."""

    layer: int
    alpha: float
    kind: ClassVar[str] = "scale"
    words: ClassVar[tuple[str, ...]] = ("scale",)
    example: ClassVar[str] = "scale:L1@2"

    @classmethod
    def parse(cls, word, body, text):
        head, alpha = split_alpha(body, text)
        if not re.fullmatch(r"L\d+", head):
            raise SpecError(f"{text!r}: expected scale:L<layer>@alpha")
        return cls(parse_int(head[1:], "layer", text), parse_alpha(alpha, text))

    def format(self):
        return f"scale:L{self.layer}@{format_alpha(self.alpha)}"

    def validate(self, model):
        model.check_layer("vlm", self.layer)

    def hooks(self, model, record=False):
        self.validate(model)
        return [(f"vlm.L{self.layer}.mlp.act", lambda act, ctx: act * self.alpha)]


@pytest.fixture
def scale_kind():
    register_steer(ScaleSteer)
    yield ScaleSteer
    unregister_steer("scale")


def test_a_registered_toy_kind_works_end_to_end(scale_kind, tiny_model, tmp_path):
    from core.experiments.sweep import load_sweep

    steers = parse_spec('scale:L1@2;prompt:"quickly "')
    assert steers[0] == ScaleSteer(1, 2.0) and format_spec(steers) == 'scale:L1@2;prompt:"quickly "'
    obs = tiny_model.example_observation()

    def act(spec):
        with apply_steers(tiny_model, spec), tiny_model.run_with_cache(["vlm.L1.mlp.act"]) as cache:
            tiny_model.reset()
            torch.manual_seed(0)
            tiny_model.select_action(obs)
        return cache["vlm.L1.mlp.act"][0]

    torch.testing.assert_close(act("scale:L1@2"), 2 * act(None))
    with pytest.raises(IndexError, match="vlm layer 9 out of range"):
        with apply_steers(tiny_model, "scale:L9@2"):
            pass
    sweep = tmp_path / "s.yaml"
    sweep.write_text("tasks: [{suite: libero_object, task: 0, inits: 2}]\n"
                     "conditions:\n  - {name: scaled, spec: 'scale:L1@2', alphas: [0.5, 3]}\n")
    assert [j.spec for j in load_sweep(sweep)] == ["scale:L1@0.5", "scale:L1@3"] * 2


def test_kind_gone_after_unregister():
    with pytest.raises(SpecError, match="steer kind 'scale'"):
        parse_spec("scale:L1@2")


def test_blank_greys_the_named_camera_for_the_policy_only(tiny_model):
    import torch

    from core.steering.apply import steered_observation

    (steer,) = parse_spec("blank:image")
    assert steer.format() == "blank:image" and steer.alpha is None and steer.hooks(tiny_model) == []
    steer.validate(tiny_model)
    with pytest.raises(SpecError, match=r"camera 'image9' is invalid: expected one of image, all"):
        parse_spec("blank:image9")[0].validate(tiny_model)
    obs = tiny_model.example_observation()
    obs["observation.images.image2"] = obs["observation.images.image"].clone()  # a second camera stays as it was
    seen = steered_observation(obs, "blank:image")
    assert torch.all(seen["observation.images.image"] == 0.5)
    assert torch.equal(seen["observation.images.image2"], obs["observation.images.image2"])
    assert not torch.all(obs["observation.images.image"] == 0.5)  # the caller's observation is untouched
    assert torch.equal(seen["observation.state"], obs["observation.state"]) and seen["task"] == obs["task"]
    assert all(torch.all(v == 0.5) for k, v in steered_observation(obs, "blank:all").items() if "images" in k)

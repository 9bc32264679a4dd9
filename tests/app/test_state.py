"""The dashboard's steering state always maps to one spec string of the CLI grammar (and back)."""

import pytest

from app.state import SteeringState, state_from_spec
from core.steering.spec import format_spec, parse_spec


def test_neuron_clamp_with_multiplier_and_window():
    st = SteeringState()
    st.add_feature("L25:1187", 5)
    st.add_feature("L27:188", -2.5)
    st.multiplier = 2.0
    st.window = (10, 40)
    assert st.spec() == "clamp:L25:1187@10[steps=10-40];clamp:L27:188@-5[steps=10-40]"
    assert format_spec(parse_spec(st.spec())) == st.spec()


def test_modes_prompt_and_disabled():
    st = SteeringState(prompt="move fast, ")
    st.set_mode("neuron add")
    st.add_feature("L19:1207", 3)
    assert st.spec() == 'prompt:"move fast, ";add:L19:1207@3'
    st.enabled = False
    assert st.spec() == 'prompt:"move fast, "'
    st = SteeringState(mode="SAE feature", layer=16)
    st.add_feature("345", 8)
    assert st.spec() == "sae:L16:F345@8" and st.intended_features() == [345]
    st.set_mode("SAE vector")
    st.vector, st.vector_alpha = "open_close", 4
    assert st.spec() == "sae:L16:v=open_close@4;sae:L16:F345@8"  # features add to the vector
    st.features.clear()
    assert st.spec() == "sae:L16:v=open_close@4"
    assert SteeringState().spec() == "none"


def test_switching_between_neuron_and_sae_clears_features():
    st = SteeringState()
    st.add_feature("L25:1187")
    st.set_mode("SAE feature")
    assert st.features == {}


@pytest.mark.parametrize("bad", ["L25", "x:1", "L25:abc"])
def test_bad_feature_names_the_text(bad):
    with pytest.raises(ValueError, match="neuron"):
        SteeringState().add_feature(bad)
    with pytest.raises(ValueError, match="F<index>"):
        SteeringState(mode="SAE feature").add_feature(bad)


@pytest.mark.parametrize("spec", ["clamp:L25:1187@5", "add:L19:1207@-3[steps=0-20]", "sae:L16:F3@8",
                                  "sae:L16:v=open_close@4", 'prompt:"go fast, ";clamp:L25:1187@5'])
def test_spec_round_trips_through_the_state(spec):
    assert state_from_spec(spec).spec() == spec


@pytest.mark.parametrize("spec", [
    "clamp:L25:1187-@10",                                   # signed neuron (negative side)
    "add:L25:1187-@-3[steps=0-20]",
    "concept:fast/3@10",                                    # kept whole, with its own α
    "random:5/L21-26@5#3",
    "sae:L16:v=open_close@8",
    "sae:L16:F3@8[mode=set]",
    "random-vector:L16:~open_close@8#2",                    # a vector's matched random control
    "clamp:L25:1187@5;sae:L16:F3@8",                        # two modes at once: the second is kept whole
    'prompt:"go fast, ";concept:slow/2@-4',
])
def test_every_spec_kind_applies_fully(spec):
    st = state_from_spec(spec)
    assert st.spec() == spec


def test_every_registered_kind_example_applies_fully():
    """A new steer kind reaches the dashboard without a widget: its example survives the state (a
    neuron cluster as one steer per neuron, the dashboard's canonical form: the same clamps)."""
    from dataclasses import replace

    from core.steering.registry import steer_kinds
    from core.steering.spec import parse_spec

    def per_neuron(spec):
        return [replace(s, neurons=(r,)).format() if s.kind == "neuron" else s.format()
                for s in parse_spec(spec) for r in (s.neurons if s.kind == "neuron" else (None,))]

    for cls in steer_kinds().values():
        assert per_neuron(state_from_spec(cls.example).spec()) == per_neuron(cls.example), cls.kind


def test_sae_vector_spec_fills_the_vector_and_its_intended_features():
    st = state_from_spec("sae:L16:v=open_close@8")
    assert (st.mode, st.vector, st.vector_alpha, st.layer) == ("SAE vector", "open_close", 8, 16)
    from core.sae.coactivation import intended_of
    from core.sae.vector import load_vector

    written = intended_of(load_vector("open_close").v)  # every feature the vector writes (as `vlalens sae coact`)
    assert written and st.intended_features() == written


def test_multiplier_scales_extras_and_picks_from_other_lists_join_as_steers():
    st = state_from_spec("concept:fast/3@10")
    st.multiplier = 0.5
    assert st.spec() == "concept:fast/3@5"
    st = SteeringState(mode="SAE vector", vector="open_close", vector_alpha=4)
    assert st.add_feature("F77", -5) == "F77"
    assert st.add_feature("L25:1187-", 5) == "clamp:L25:1187-@5"  # a neuron in an SAE mode: its own steer
    assert st.spec() == "sae:L16:v=open_close@4;sae:L16:F77@-5;clamp:L25:1187-@5"
    assert state_from_spec(st.spec()).spec() == st.spec()
    st = SteeringState()
    assert st.add_feature("F9", 2) == "sae:L16:F9@2"  # an SAE feature in a neuron mode
    assert st.add_feature("L25:1187-") == "L25:1187-"
    assert st.spec() == "clamp:L25:1187-@5;sae:L16:F9@2"

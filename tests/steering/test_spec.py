"""The steering spec grammar: exact round trips and clear errors."""

from __future__ import annotations

import pytest

from core.steering.spec import (ConceptSteer, NeuronRef, NeuronSteer, PromptSteer, RandomSteer, SaeSteer, SpecError, Window,
                                format_spec, parse_spec, with_alpha)

CANONICAL = [
    "clamp:L25:1187,L27:188@5",
    "add:L25:1187@-3",
    'prompt:"move fast, "',
    "random:5@5#3",
    "random:5/L21-26@5#3",
    "random:L26,L23,L25@2.5#7",
    "sae:L16:F345@8",
    "sae:L16:v=open_close@4",
    "sae:L12:v=vectors/oc.safetensors@-2",
    "sae:L12:F1,F2@0.5[pos=last,mode=set,err=drop]",
    "clamp:expert.L3:40@1[pos=last,steps=0-20]",
    "clamp:L25:1187-,L27:188-,L24:108-@10",
    "add:L25:1187-,L27:188@-2.5[steps=3-3]",
    "random:L25-,L27-,L24-@10#3",
    "random:L25,L27-@5#0",
    "concept:fast/3@10",
    "concept:slow/2/L21-26@-5[pos=last,op=add]",
    "clamp:expert.L1:4-@2",
    'clamp:L1:2@5;prompt:"a; b"',
    "add:L2:3@0.1",
]


@pytest.mark.parametrize("text", CANONICAL)
def test_round_trip(text):
    steers = parse_spec(text)
    assert format_spec(steers) == text
    assert parse_spec(format_spec(steers)) == steers


def test_parsed_values():
    (s,) = parse_spec("clamp:L25:1187,expert.L3:7@5[steps=2-9]")
    assert s == NeuronSteer("clamp", (NeuronRef(25, 1187), NeuronRef(3, 7, "expert")), 5.0, Window("all", (2, 9)))
    assert s.neurons[1].hook_name == "expert.L3.mlp.act"
    assert s.window.active(2) and s.window.active(9) and not s.window.active(10)  # inclusive
    assert not s.window.active(1)
    assert parse_spec("random:L21,L21,L24@5#2") == [RandomSteer(alpha=5.0, seed=2, layers=(21, 21, 24))]
    assert parse_spec('prompt:"move fast, "') == [PromptSteer("move fast, ")]
    assert parse_spec("none") == [] and parse_spec("") == [] and format_spec([]) == "none"
    assert parse_spec(["clamp:L1:1@1", "sae:L2:F3@4"])[1] == SaeSteer(layer=2, alpha=4.0, features=(3,))
    assert with_alpha(parse_spec("clamp:L1:1@1")[0], 7).alpha == 7.0


def test_signed_refs():
    (s,) = parse_spec("clamp:L25:1187-,L27:188,expert.L3:7-@10")
    assert [r.sign for r in s.neurons] == [-1, 1, -1]
    assert s.neurons[0] == NeuronRef(25, 1187, "vlm", -1) and s.neurons[2].hook_name == "expert.L3.mlp.act"
    # An explicit '+' is the unsigned default; the canonical form drops it.
    assert parse_spec("clamp:L25:1187+@10") == parse_spec("clamp:L25:1187@10")
    assert format_spec(parse_spec("clamp:L25:1187+@10")) == "clamp:L25:1187@10"
    # Old unsigned specs keep their meaning: every sign +1, random layers without signs.
    assert parse_spec("random:L25,L27@5#0") == [RandomSteer(alpha=5.0, seed=0, layers=(25, 27))]
    assert parse_spec("random:L25-,L27@5#0")[0].signs == (-1, 1)
    assert with_alpha(s, -3).neurons == s.neurons and with_alpha(s, -3).alpha == -3.0


def test_concept_and_ranges_parse():
    (c,) = parse_spec("concept:fast/3/L21-26@10")
    assert c == ConceptSteer("fast", 3, 10.0, layer_range=(21, 26))
    assert c.alpha == 10.0 and with_alpha(c, -5).alpha == -5.0
    (r,) = parse_spec("random:5/L21-21@5#3")  # one layer: a == b is a valid inclusive range
    assert r.layer_range == (21, 21)
    (n,) = parse_spec("clamp:L1:1@1[steps=4-4]")
    assert n.window.active(4) and not n.window.active(3) and not n.window.active(5)


@pytest.mark.parametrize("bad, message", [
    ("clamp:L25:x@5", "neuron 'L25:x'"),
    ("clamp:L25:1@nan", "must be finite"),
    ("clamp:L25:1@inf", "must be finite"),
    ("clamp:L25:1", "needs '@alpha'"),
    ("random:5@5", "needs '#seed'"),
    ("random:0@5#1", "count 0"),
    ("random:5/L26-21@5#1", "layer range '26-21'"),
    ("random:5/L26-21@5#1", "a <= b (inclusive"),
    ("random:L25x@5#1", "layer 'L25x'"),
    ("clamp:L25:1187--@5", "neuron 'L25:1187--'"),
    ("concept:fast@5", "concept:<name>/<k>"),
    ("concept:nosuch/3@5", "concept 'nosuch'.*expected one of .*fast"),
    ("concept:fast/0@5", "count 0"),
    ("concept:fast/3/L9-2@5", "layer range '9-2'"),
    ("concept:fast/3@5[op=mul]", "op='mul'"),
    ("sae:L1:G3@1", "feature 'G3'"),
    ("sae:L1:v=x@1[mode=set]", "mode=set applies to features"),
    ("foo:bar", "steer kind 'foo'.*expected one of blank, clamp, add, concept, dir, prompt, random, random-dir, sae, random-vector, target, none"),
    ("clamp:L1:1@1[pos=mid]", "pos='mid'"),
    ("clamp:L1:1@1[steps=5-4]", "steps '5-4'.*a <= b"),
    ("clamp:L1:1@1[color=red]", "option 'color=red'"),
    ("prompt:abc", "double quotes"),
    ('prompt:"abc', "unterminated quote"),
])
def test_errors_name_the_bad_value(bad, message):
    with pytest.raises(SpecError, match=message.replace("[", r"\[").replace("(", r"\(")):
        parse_spec(bad)


def test_random_vector_spec_errors_name_the_bad_part():
    import pytest

    from core.steering.spec import SpecError, parse_spec

    for bad, needle in (("random-vector:L16:~open_close@16", "#seed"),
                        ("random-vector:L16:open_close@16#0", "~<vector>"),
                        ("random-vector:16:~open_close@16#0", "L<layer>"),
                        ("random-vector:L16:~open_close@16#0[err=x]", "err='x'")):
        with pytest.raises(SpecError, match=needle.replace("[", r"\[").replace("(", r"\(")):
            parse_spec(bad)


def test_matched_control_of_each_kind():
    from core.steering.spec import matched_control

    assert matched_control("clamp:L27:230,L21:282@5", 3) == "random:L27,L21@5#3"
    assert matched_control("clamp:L25:1187-,L27:188-@10[steps=0-20]") == "random:L25-,L27-@10#0[steps=0-20]"
    assert matched_control("concept:fast/3/L21-26@10", 2) == "random:~fast/3/L21-26@10#2"
    assert matched_control("sae:L16:v=open_close@8[sae=/x]", 1) == "random-vector:L16:~open_close@8#1[sae=/x]"
    assert matched_control('prompt:"go ";clamp:L25:1187-@5') == 'prompt:"go ";random:L25-@5#0'  # the prompt stays
    import pytest

    from core.steering.spec import SpecError

    assert matched_control("add:L25:1187-@3") == "random:L25-@3#0[op=add]"
    assert matched_control("concept:slow/2@4[op=add]", 1) == "random:~slow/2@4#1[op=add]"
    assert matched_control("sae:L16:F345,F12@8", 2) == "random-vector:L16:~F345,F12@8#2"
    for none in ("sae:L16:F3@8[mode=set]", "clamp:expert.L3:40@2", 'prompt:"go "', "random:5@5#0"):
        with pytest.raises(SpecError, match="has no matched random control"):
            matched_control(none)


def test_shipped_sweeps_name_the_matched_control_of_each_cell():
    """Every `control:` in the shipped sweeps runs exactly the cell's matched random control; a further control
    in its list is that control drawn from another covariance (`cov=resid`), nothing else changed."""
    from dataclasses import replace

    import yaml

    from core.experiments.sweep import control_list
    from core.paths import REPO
    from core.steering.spec import matched_control, parse_spec

    checked = further = 0
    for f in sorted((REPO / "assets" / "sweeps").glob("*.yaml")):
        conds = {c["name"]: c for c in yaml.safe_load(f.read_text())["conditions"]}
        for c in conds.values():
            names = control_list(c.get("control"), c["name"])
            if names:
                matched = matched_control(c["spec"])
                assert conds[names[0]]["spec"] == matched, (f.name, c["name"])
                checked += 1
            for other in names[1:]:
                (drawn,), (m,) = parse_spec(conds[other]["spec"]), parse_spec(matched)
                assert drawn != m and replace(drawn, cov=m.cov) == m, (f.name, c["name"], other)
                further += 1
    assert checked >= 6 and further >= 1


def test_random_add_draws_resolve_to_adds(tiny_model):
    from core.steering.spec import format_spec, parse_spec, resolve_spec

    spec = "random:L1-,L2@3#0[op=add]"
    assert format_spec(parse_spec(spec)) == spec
    got = resolve_spec(tiny_model, spec)
    assert got.startswith("add:L1:") and ",L2:" in got and got.endswith("@3")
    assert resolve_spec(tiny_model, "random:L1-,L2@3#0").replace("clamp:", "add:") == got  # same draw, other op
    import pytest

    from core.steering.spec import SpecError

    with pytest.raises(SpecError, match="op='x'"):
        parse_spec("random:L1@3#0[op=x]")

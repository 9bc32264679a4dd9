"""One rule for "intended" SAE features (core.sae.coactivation.intended_features): the dashboard's
co-activation panel and `vlalens sae coact` mark the same features for the same steer."""

from __future__ import annotations

import json

import pytest

from app.state import state_from_spec
from core.sae.coactivation import intended_features, intended_of
from core.sae.vector import load_vector
from core.steering.spec import parse_spec


def test_a_vector_intends_every_feature_it_writes_and_listed_features_themselves():
    v = load_vector("open_close").v
    assert intended_features(parse_spec("sae:L16:v=open_close@8")) == intended_of(v) == v.nonzero().flatten().tolist()
    assert intended_features(parse_spec("sae:L16:F345,F12@8;prompt:\"fast \";sae:L16:F12@2")) == [345, 12]


@pytest.mark.parametrize("spec", ["sae:L16:v=open_close@8", "sae:L16:F345,F12@8"])
def test_dashboard_and_cli_coact_agree(spec, capsys):
    from core.cli import main

    assert main(["sae", "coact", "--spec", spec, "--n", "2", "--top", "5", "--json"]) == 0
    out = capsys.readouterr().out
    cli = json.loads(out[out.index("{\n"):])  # (loading notes may come first)
    assert cli["intended"] == state_from_spec(spec).intended_features() == intended_features(parse_spec(spec))
    assert all(r["intended"] == (r["feature"] in cli["intended"]) for r in cli["table"])

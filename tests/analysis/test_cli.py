"""`vlalens vocab|neurons|density` in-process: exact JSON shapes and error exits."""

import json

import pytest

from core import cli
from core.cli import analysis as A



def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_vocab_json(capsys, real_weights):
    code, out, _ = run(capsys, "vocab", "--layer", "25", "--neuron", "1187", "--top", "5", "--json", "--model", "smollm2")
    d = json.loads(out)
    assert code == 0 and list(d) == ["layer", "neuron", "final_norm", "pos", "neg"]
    assert (d["layer"], d["neuron"], d["final_norm"]) == (25, 1187, True)
    assert len(d["pos"]) == len(d["neg"]) == 5
    assert all(list(t) == ["token", "id", "score"] for t in d["pos"] + d["neg"])
    code, out, _ = run(capsys, "vocab", "--layer", "25", "--neuron", "1187", "--sign", "neg", "--json",
                       "--no-final-norm", "--model", "smollm2")
    d = json.loads(out)
    assert "pos" not in d and len(d["neg"]) == 20 and d["final_norm"] is False


def test_vocab_table(capsys):
    code, out, _ = run(capsys, "vocab", "--layer", "0", "--neuron", "3", "--top", "3", "--model", "smollm2")
    assert code == 0 and "L0:3" in out and len(out.strip().splitlines()) == 5


@pytest.mark.parametrize("argv,msg", [
    (["--layer", "30", "--neuron", "0"], "layer 30 out of range: valid layers are 0..29"),
    (["--layer", "2", "--neuron", "1536"], "neuron 1536 out of range for layer 2: valid indices are 0..1535"),
    (["--layer", "2", "--neuron", "1", "--top", "0"], "top-k 0 out of range"),
])
def test_vocab_errors(capsys, argv, msg):
    code, _, err = run(capsys, "vocab", *argv, "--model", "smollm2")
    assert code == 2 and msg in err


def test_neurons_json(capsys, real_proj):
    code, out, _ = run(capsys, "neurons", "--concept", "fast", "--layers", "21-26", "--top", "4", "--json",
                       "--model", "smollm2")
    rows = json.loads(out)
    assert code == 0 and len(rows) == 4
    assert all(list(r) == ["ref", "layer", "neuron", "sign", "score", "tokens"] for r in rows)
    assert all(r["ref"] == f"L{r['layer']}:{r['neuron']}{'-' if r['sign'] == '-' else ''}" for r in rows)
    assert all(21 <= r["layer"] <= 26 and r["sign"] in "+-" and len(r["tokens"]) == 30 for r in rows)
    code, out, _ = run(capsys, "neurons", "--concept", "fast", "--top", "3", "--model", "smollm2")
    assert code == 0 and all(line.split()[0].startswith("L") for line in out.splitlines()[1:])  # L25:1187- spelling


def test_neurons_of_your_own_words(capsys, real_proj):
    """--words: an object's name as the concept (seed B's search for 'milk'), every hit's tokens hold it."""
    code, out, _ = run(capsys, "neurons", "--words", "Milk", "dairy", "--top", "3", "--json", "--model", "smollm2")
    rows = json.loads(out)
    assert code == 0 and len(rows) == 3
    assert all({"milk", "dairy"} & {t.strip().lower() for t in r["tokens"]} for r in rows)
    with pytest.raises(SystemExit):  # argparse's own refusal of both
        run(capsys, "neurons", "--words", "milk", "--concept", "fast", "--model", "smollm2")
    assert "not allowed with argument" in capsys.readouterr().err


def test_neurons_errors(capsys, real_proj):
    code, _, err = run(capsys, "neurons", "--concept", "zoom", "--model", "smollm2")
    assert code == 2 and "unknown concept 'zoom'" in err and "fast" in err and "risk" in err
    code, _, err = run(capsys, "neurons", "--concept", "fast", "--layers", "5-40", "--model", "smollm2")
    assert code == 2 and "layer range 5-40 invalid" in err


def test_density_json(capsys, monkeypatch, real_weights, plant):
    # Real unembedding, one small planted layer: stands in for the 30-layer run (a slow test).
    monkeypatch.setattr(A, "language_weights", lambda args: plant(real_weights, [[" red", " blue", " green", " pink"]], 4))
    code, out, _ = run(capsys, "density", "--json", "--null", "6")
    rows = json.loads(out)
    assert code == 0 and len(rows) == 1
    assert list(rows[0]) == ["layer", "lexical", "embedding", "lexical_null", "embedding_null"]
    code, out, _ = run(capsys, "density", "--null", "6")
    assert code == 0 and "lexical" in out.splitlines()[0]


def test_vocab_default_model_is_smollm2_text(capsys, embedded_model, real_weights):
    """The embedded policy's VLM text model carries SmolLM2-135M's weights: same value vectors."""
    lw = embedded_model.language_weights()
    assert lw.n_layers == real_weights.n_layers and lw.d_mlp == real_weights.d_mlp
    code, out, _ = run(capsys, "vocab", "--layer", "25", "--neuron", "1187", "--sign", "neg", "--top", "8",
                       "--json", "--device", "cpu")
    _, ref, _ = run(capsys, "vocab", "--layer", "25", "--neuron", "1187", "--sign", "neg", "--top", "8",
                    "--json", "--model", "smollm2")
    assert code == 0 and [t["id"] for t in json.loads(out)["neg"]] == [t["id"] for t in json.loads(ref)["neg"]]

import json

import torch

from core.cli import main


def test_vector_command_json(tmp_path, capsys):
    zp = torch.zeros(20, 64)
    zn = torch.zeros(20, 64)
    zp[:, 7] = 2.0
    zn[:, 9] = 1.0
    pairs = tmp_path / "pairs.pt"
    torch.save(dict(z_pos=zp, z_neg=zn, pairs=[("a", "b")] * 20, axis="open_close", layer=16, sae="x",
                    hook_name="vlm.L16.resid_post"), pairs)
    out = tmp_path / "oc.safetensors"
    assert main(["sae", "vector", "--pairs", str(pairs), "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["path"] == str(out) and out.exists()
    assert [r["feature"] for r in res["table"][:2]] == [7, 9] and res["meta"]["pairs"] == 20


def test_list_json_names_the_shipped_sae(capsys):
    assert main(["sae", "list", "--json"]) == 0
    saes = {s["name"]: s for s in json.loads(capsys.readouterr().out)["saes"]}
    shipped = saes["smolvla135-L16-topk4096"]  # assets/sae: the embedded model's layer-16 SAE
    assert shipped["hook_name"] == "vlm.L16.resid_post" and shipped["d_in"] == 576 and shipped["d_sae"] == 4096


def test_coact_of_a_vector_and_of_its_random_control(tmp_path, capsys, tiny_llama, tiny_sae_dir):
    """`sae coact` takes the random-vector control too: its intended features are its own draw, none
    of the vector's."""
    from core.models.llama_vla import save_llama_vla
    from core.sae.vector import save_vector, steering_vector

    model_dir = save_llama_vla(tiny_llama, tmp_path / "model")
    zp, zn = torch.zeros(20, 128), torch.zeros(20, 128)
    zp[:, 7], zn[:, 9] = 2.0, 1.0
    vec = save_vector(steering_vector(zp, zn, layer=1, sae=str(tiny_sae_dir)), tmp_path / "oc.safetensors")
    intended = {}
    for spec in (f"sae:L1:v={vec}@4[sae={tiny_sae_dir}]", f"random-vector:L1:~{vec}@4#0[sae={tiny_sae_dir}]"):
        assert main(["sae", "coact", "--model", str(model_dir), "--n", "2", "--spec", spec, "--json"]) == 0
        res = json.loads(capsys.readouterr().out)
        assert res["rows"] > 0 and res["spec"] == spec
        intended[spec.split(":")[0]] = {r["feature"] for r in res["table"] if r["intended"]}
    assert intended["sae"] <= {7, 9} and intended["sae"]
    assert intended["random-vector"] and not intended["random-vector"] & {7, 9}

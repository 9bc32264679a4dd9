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


def test_list_and_help(capsys):
    assert main(["sae", "list", "--json"]) == 0
    assert "saes" in json.loads(capsys.readouterr().out)

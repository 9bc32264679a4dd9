"""New-chunk latency of a real-size SmolVLA (smolvla_base's architecture, ~450M parameters) on this CPU.

No SmolVLM/SmolVLA weights exist offline, and timing needs none: the SmolVLM2-500M config is written
by hand (text: SmolLM2-360M's, hidden 960, FFN 2560, 32 layers, 15 heads / 5 KV heads; vision: SigLIP
base/16 at 512 px, 12 layers, pixel shuffle 4 -> 64 tokens per image) and SmolVLA keeps 16 VLM layers,
expert width 0.75, 50-action chunks, 10 denoising steps, as smolvla_base. Weights are random; two
cameras (LIBERO's), through the project's HookedVLA, one torch thread (as sweep workers run).

    .venv/bin/python benchmarks/bench_smolvla_450m.py [--chunks 3] [--threads 1] [--cameras 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

TEXT = dict(hidden_size=960, intermediate_size=2560, num_hidden_layers=32, num_attention_heads=15,
            num_key_value_heads=5, head_dim=64, rope_theta=100000.0, max_position_embeddings=8192)
VISION = dict(hidden_size=768, intermediate_size=3072, num_hidden_layers=12, num_attention_heads=12,
              image_size=512, patch_size=16)
SCALE_FACTOR = 4  # 32 x 32 patches -> 8 x 8 = 64 image tokens
POLICY = dict(num_vlm_layers=16, expert_width_multiplier=0.75, chunk_size=50, n_action_steps=50, num_steps=10,
              resize_imgs_with_padding=(512, 512), tokenizer_max_length=48)


def build_vlm_dir(out: Path) -> Path:
    """A SmolVLM2-500M-shaped config + processor dir (the embedded model's tokenizer: SmolLM2's)."""
    import json

    from core.models.embedded.build import build_vlm_dir as build_small

    build_small(out, text_overrides=TEXT, vision=VISION)
    # build_small writes the embedded model's 2x pixel shuffle and 16-token image sequence; the real
    # model shuffles by 4 (64 tokens at 512 px): set both, in the config and in the processor.
    cfg = json.loads((out / "config.json").read_text())
    cfg["scale_factor"] = SCALE_FACTOR
    (out / "config.json").write_text(json.dumps(cfg, indent=2))
    tokens = (VISION["image_size"] // VISION["patch_size"] // SCALE_FACTOR) ** 2
    for name in ("processor_config.json", "preprocessor_config.json"):
        f = out / name
        if f.exists():
            d = json.loads(f.read_text())
            if "image_seq_len" in d:
                d["image_seq_len"] = tokens
            f.write_text(json.dumps(d, indent=2))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--chunks", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cameras", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.smolvla.configuration_smolvla import SmolVLAConfig
    from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

    from core.models.smolvla.model import HookedVLA
    from core.models.smolvla.load import notes_to_stderr

    print(f"[machine] {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}, {args.threads} torch thread(s)")
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        vlm = build_vlm_dir(Path(d) / "smolvlm2-500m")
        images = {f"observation.images.camera{i}": PolicyFeature(FeatureType.VISUAL, (3, 256, 256))
                  for i in range(args.cameras)}
        cfg = SmolVLAConfig(vlm_model_name=str(vlm), load_vlm_weights=False, device="cpu",
                            input_features={**images, "observation.state": PolicyFeature(FeatureType.STATE, (8,))},
                            output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))}, **POLICY)
        torch.manual_seed(0)
        with notes_to_stderr():
            policy = SmolVLAPolicy(cfg).eval()
        pre, post = make_pre_post_processors(policy.config, dataset_stats=None)
        model = HookedVLA(policy, pre, post, name="smolvla-450m-random", device="cpu")
        n_params = sum(p.numel() for p in policy.parameters())
        print(f"built in {time.perf_counter() - t:.0f} s: {n_params / 1e6:.0f}M parameters, {args.cameras} camera(s), "
              f"chunk {cfg.chunk_size}, {cfg.num_steps} denoising steps, {cfg.num_vlm_layers} VLM layers kept")
        obs = model.example_observation("pick up the alphabet soup and place it in the basket")
        times, cpu = [], []
        for i in range(args.chunks):
            model.reset()
            torch.manual_seed(i)
            t, c = time.perf_counter(), time.process_time()
            model.select_action(obs)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)  # what the chunk costs on an idle core, near enough
            print(f"chunk {i}: {times[-1]:.1f} s wall, {cpu[-1]:.1f} CPU-s (load average {os.getloadavg()[0]:.1f})",
                  flush=True)
        t = time.perf_counter()
        for _ in range(5):
            model.select_action(obs)
        queued = (time.perf_counter() - t) / 5
    best, best_cpu = min(times[1:] or times), min(cpu[1:] or cpu)
    print(f"new chunk: {best:.1f} s wall, {best_cpu:.1f} CPU-s (best after the first), queued action "
          f"{1e3 * queued:.1f} ms; per control step at {cfg.n_action_steps} executed actions per chunk: "
          f"{best_cpu / cfg.n_action_steps:.2f} CPU-s")


if __name__ == "__main__":
    main()

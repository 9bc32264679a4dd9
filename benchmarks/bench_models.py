"""Embedded SmolVLA-135 latency and hook overhead, measured side by side in one run.

    .venv/bin/python benchmarks/bench_models.py [--repeats N] [--threads T] [--model DIR] [--versus DIR ...]

`--floor`: where a chunk's time goes on this CPU: its FLOPs (torch's FlopCounterMode), the time of one
square GEMM of the same FLOPs on the same thread in the same run (the floor) and chunk ÷ floor; the same
chunk through LeRobot's own code (core/models/smolvla/denoise.py: lerobot_path), its time and how far its
actions are from ours; the VLM
prefix alone vs the expert's denoising (chunk − prefix); and from torch.profiler the share of the time in
matrix products, in the other ops, and outside any op (Python and dispatch).

`--versus`: other checkpoints (e.g. an older embedded one by path) timed in the same rounds, interleaved
with the first, and their new-chunk time given as a ratio to it. `--second-camera`: beside them, the
embedded default reading the wrist camera too (its expert weights, the second image through the same
vision tower): what a second camera would cost a chunk.
"""

from __future__ import annotations

import argparse
import time

import torch

from core.models import load_model
from core.models.hooks import chunk_noise


def time_chunks(model, obs, repeats):
    times = []
    for i in range(repeats):
        model.reset()
        torch.manual_seed(i)
        t = time.perf_counter()
        model.select_action(obs)
        times.append(time.perf_counter() - t)
    return sorted(times)[len(times) // 2]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: fastest on this shared 2-core box)")
    ap.add_argument("--model", default=None, help="the model to time (default: the embedded one)")
    ap.add_argument("--versus", nargs="*", default=[], metavar="DIR", help="models timed beside it, as ratios")
    ap.add_argument("--floor", action="store_true", help="the chunk against its FLOP floor, with the profile split")
    ap.add_argument("--second-camera", action="store_true", help="the embedded default with the wrist camera too")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model(args.model, "cpu")
    obs = model.example_observation("pick up the alphabet soup and place it in the basket")
    if args.second_camera:
        args.versus.append(str(with_second_camera()))
    if args.versus:
        versus(model, obs, args.versus, args.repeats)
    if args.floor:
        floor(model, obs, args.repeats)
    time_chunks(model, obs, 2)  # warm-up
    noop = [(n, lambda a, c: None) for n in model.hook_names() if ".mlp.act" in n]
    # Interleave plain and hooked runs so load changes hit both alike.
    plain, hooked = [], []
    for _ in range(3):
        plain.append(time_chunks(model, obs, args.repeats))
        with model.hooks(noop):
            hooked.append(time_chunks(model, obs, args.repeats))
    chunk, chunk_h = min(plain), min(hooked)
    model.reset()
    model.select_action(obs)
    t = time.perf_counter()
    for _ in range(model.info.n_action_steps - 1):
        model.select_action(obs)
    queued = (time.perf_counter() - t) / (model.info.n_action_steps - 1)
    print(f"new chunk ({model.info.chunk_size} actions, {model.policy.config.num_steps} denoising steps): {chunk:.3f} s")
    print(f"queued action: {queued * 1000:.1f} ms")
    print(f"no-op hooks on all {len(noop)} mlp.act points: {chunk_h:.3f} s per chunk; overhead ratio {chunk_h / chunk:.3f}")


def _median(fn, repeats) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return sorted(times)[len(times) // 2]


def floor(model, obs, repeats) -> None:
    """A new chunk beside one GEMM of its FLOPs, and the profile split (see the module docstring)."""
    from torch.profiler import ProfilerActivity, profile
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        model.predict_chunk(obs)
    flops = counter.get_total_flops()
    n = round((flops / 2) ** (1 / 3))
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)  # warm-up
    from core.models.smolvla.denoise import lerobot_path

    reference = lerobot_path(model.policy.model.vlm_with_expert)
    gemms, chunks, lerobots = [], [], []
    for _ in range(repeats):  # interleaved, so a change of load hits the floor and both paths alike
        gemms.append(_median(lambda: torch.mm(a, b), 1) * flops / (2 * n ** 3))
        chunks.append(_median(lambda: model.predict_chunk(obs), 1))
        with lerobot_path(model.policy.model.vlm_with_expert):
            lerobots.append(_median(lambda: model.predict_chunk(obs), 1))
    # best of the interleaved repeats: on a shared VM the spread is load, not the code (timeit's rule)
    gemm, chunk, lerobot = (min(x) for x in (gemms, chunks, lerobots))
    print("chunk times (s):", " ".join(f"{x:.3f}" for x in chunks), "| floor:", " ".join(f"{x:.3f}" for x in gemms))
    noise = chunk_noise(model, 0)
    ours = model.predict_chunk(obs, noise=noise)
    with reference:
        theirs = model.predict_chunk(obs, noise=noise)
    prefixes, lerobot_prefixes = [], []
    for _ in range(repeats):
        prefixes.append(_median(lambda: model.run_prefix(obs), 1))
        with lerobot_path(model.policy.model.vlm_with_expert):
            lerobot_prefixes.append(_median(lambda: model.run_prefix(obs), 1))
    prefix, lerobot_prefix = min(prefixes), min(lerobot_prefixes)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t = time.perf_counter()
        model.predict_chunk(obs)
        wall = time.perf_counter() - t
    ops = prof.key_averages()
    in_ops = sum(e.self_cpu_time_total for e in ops) / 1e6
    mm = sum(e.self_cpu_time_total for e in ops if e.key in ("aten::mm", "aten::addmm", "aten::bmm")) / 1e6
    calls = sum(e.count for e in ops)
    print(f"chunk {chunk:.3f} s, {flops / 1e9:.2f} GFLOP; one {n}x{n} GEMM of the same FLOPs {gemm:.3f} s "
          f"({flops / gemm / 1e9:.1f} GFLOP/s): chunk / floor {chunk / gemm:.2f}")
    print(f"LeRobot's own code path {lerobot:.3f} s: this one {chunk / lerobot:.2f}x its time; actions differ by at "
          f"most {abs(ours - theirs).max():.1e} (largest action {abs(theirs).max():.2f})")
    print(f"VLM prefix {prefix:.3f} s (LeRobot's {lerobot_prefix:.3f} s) ({prefix / chunk:.0%}), expert denoising {chunk - prefix:.3f} s "
          f"({1 - prefix / chunk:.0%})")
    # The prefix's largest product with its weights in cache (the same one again) and from memory (each of
    # the 60 gate/up projections in turn, as a prefix pass reads them).
    mlp = [l.mlp for l in model.policy.model.vlm_with_expert.get_vlm_model().text_model.layers]
    weights = [w for m in mlp for w in (m.gate_proj.weight, m.up_proj.weight)]
    x = torch.randn(model._pad_mask.shape[1], weights[0].shape[1])
    hot = min(_median(lambda: [torch.nn.functional.linear(x, weights[0]) for _ in weights], 1) for _ in range(repeats))
    cold = min(_median(lambda: [torch.nn.functional.linear(x, w) for w in weights], 1) for _ in range(repeats))
    print(f"prefix gate/up product {tuple(x.shape)} x {tuple(weights[0].shape[::-1])}: {hot / len(weights) * 1e6:.0f} us "
          f"with its weights in cache, {cold / len(weights) * 1e6:.0f} us reading each of the {len(weights)} from memory "
          f"({cold / hot:.2f}x)")
    print(f"profiled chunk {wall:.3f} s: matrix products {mm / wall:.0%}, other ops {(in_ops - mm) / wall:.0%} "
          f"({calls} op calls in all), outside ops (Python, dispatch) {max(0.0, 1 - in_ops / wall):.0%}")


def with_second_camera():
    """The embedded default's checkpoint assembled with both LIBERO cameras as inputs (once per content)."""
    import json
    import shutil
    import tempfile
    from pathlib import Path

    from core.models.embedded.build import ASSET_DIR, materialize

    src = Path(tempfile.mkdtemp(prefix="vlalens-two-cameras-"))
    meta = json.loads((ASSET_DIR / "meta.json").read_text())
    meta["policy"] = {**meta.get("policy", {}), "cameras": ["image", "image2"]}
    (src / "meta.json").write_text(json.dumps(meta))
    (src / "expert.safetensors").symlink_to(ASSET_DIR / "expert.safetensors")
    try:
        return materialize(verbose=False, asset_dir=src)
    finally:
        shutil.rmtree(src)


def versus(model, obs, others, repeats) -> None:
    """New-chunk time of `model` and of each other checkpoint, rounds interleaved so load hits all alike."""
    from core.hashes import policy_weights

    models = [(model, obs)] + [(m, m.example_observation("pick up the alphabet soup and place it in the basket"))
                               for m in (load_model(o, "cpu") for o in others)]
    for m, o in models:
        time_chunks(m, o, 2)
    times = [[] for _ in models]
    for _ in range(3):
        for t, (m, o) in zip(times, models):
            t.append(time_chunks(m, o, repeats))
    base = min(times[0])
    for (m, _), t, name in zip(models, times, ["--model"] + list(others)):
        print(f"{name}: state_dim {m.info.state_dim}, cameras {', '.join(m.info.cameras)}, prefix "
              f"{m._pad_mask.shape[1]} tokens, weights {policy_weights(m).parent.name}: new chunk "
              f"{min(t):.3f} s ({min(t) / base:.2f}x the first)")


if __name__ == "__main__":
    main()

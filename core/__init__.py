"""VLA Lens core library: models and hook points, analysis, steering, SAEs, simulation, experiments.

"Seed A" and "seed B" in docstrings are the two studies this tool reproduces (the README cites them):
  seed A  "Controlling Vision-Language-Action Policies through Sparse Latent Directions": SAE latent
          steering (contrastive-pair steering vectors, co-activation) of a Magma-style VLA, a
          ConvNeXt encoder + LLaMA-3-8B decoder emitting action tokens (core/sae, core/models/llama_vla);
  seed B  "Steering Vision Language Action Models with Mechanistic Interpretability": value-vector
          projection and neuron clamping of SmolVLA on LIBERO (core/analysis, core/steering).
"""

__version__ = "0.1.0"

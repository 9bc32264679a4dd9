"""Steering: the spec grammar (spec.py), neuron clamps/adds (neurons.py), and their application."""

from core.steering.apply import apply_steers, steer_hooks, steered_instruction
from core.steering.spec import SpecError, format_spec, parse_spec

__all__ = ["apply_steers", "steer_hooks", "steered_instruction", "SpecError", "format_spec", "parse_spec"]

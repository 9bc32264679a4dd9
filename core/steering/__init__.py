"""Steering: the spec grammar (spec.py, grammar.py), one module per steer kind (kinds/, registered
by name in registry.py), and their application (apply.py)."""

from core.steering.apply import apply_steers, steer_hooks, steered_instruction
from core.steering.registry import Steer, register_steer, steer_kinds
from core.steering.spec import SpecError, format_spec, parse_spec, resolve_spec, with_alpha

__all__ = ["apply_steers", "steer_hooks", "steered_instruction", "Steer", "register_steer", "steer_kinds",
           "SpecError", "format_spec", "parse_spec", "resolve_spec", "with_alpha"]

"""Simulator layer: LIBERO through LeRobot's own integration (libero.py), a scripted pick-and-place
expert (scripted.py), and the offline assets/config hf-libero needs (assets.py). Importing this
package is cheap: LIBERO itself loads when the first LiberoSim is built."""

from core.sim.libero import SUITES, LiberoSim, suite_info
from core.sim.scripted import ScriptedExpert, run_expert

__all__ = ["SUITES", "LiberoSim", "ScriptedExpert", "run_expert", "suite_info"]

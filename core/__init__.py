"""lem-soccer core: the science of Asada et al. 1996, with no web or thread code.

Importing ``core`` registers the Gymnasium environment ``LemSoccer-v0``; ``gym.make_vec`` of it
builds the native vector environment (core/learning/vector_env.py).
"""
import gymnasium as _gym

__version__ = "0.1.0"

if "LemSoccer-v0" not in _gym.registry:
    _gym.register(id="LemSoccer-v0", entry_point="core.learning.env:LemSoccerEnv",
                  vector_entry_point="core.learning.vector_env:LemSoccerVectorEnv")

"""Physics check of a wrench schedule in MuJoCo (the ``pipeline[sim]`` extra).

``model``: the MuJoCo model of an insertion (the container as convex slabs, the insertor a free
body with a quasi-static admittance); ``trial``: one trial (a pose, a constant wrench, the
outcome); ``campaign``: every trial of a schedule (command, baseline push, region agreement) and
the simulation.json document. Importing this package does not import MuJoCo.
"""

from .campaign import CampaignOptions, simulate_schedule
from .model import SimulationModel, SimulationOptions, build_model
from .trial import Observation, classify, run_trial

__all__ = ["CampaignOptions", "simulate_schedule", "SimulationModel", "SimulationOptions", "build_model",
           "Observation", "classify", "run_trial"]

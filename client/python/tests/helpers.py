"""Requests the tests share (the SPEC's paper-square scenario, small budgets)."""

from google.protobuf import json_format

import swarmgear
from swarmgear import pb

from conftest import EXAMPLES

PAPER_SQUARE = EXAMPLES / "paper-square.toml"


def paper_square_simulation() -> "pb.swarmgear.SimulateRequest":
    """Star of three followers on the 0.6 m triangle, the paper's impedance set (SPEC §3, §6)."""
    s = pb.swarmgear
    return s.SimulateRequest(
        swarm=s.SwarmSimulation(
            leader=s.Trajectory(paper_square=s.PaperSquare()),
            swarm=s.SwarmSetup(
                topology=s.Topology(preset=s.PresetTopology(preset=s.TOPOLOGY_PRESET_STAR, followers=3)),
                formation=s.Formation(polygon=s.RegularPolygon(circumradius_m=0.6)),
                control_period_s=0.025,
            ),
            impedance=s.ImpedanceParams(mass_kg=1.9, damping_n_s_m=12.6, stiffness_n_m=20.88, velocity_gain_n_s_m=-12.0),
        ),
        seed=1,
    )


def small_formation(evaluations: int = 20, seed: int = 0) -> dict:
    """The paper-square TOML's request (through `swarmgear request`) as a dict, with a small
    budget and no reference search, for speed."""
    spec = json_format.MessageToDict(swarmgear.load_request(PAPER_SQUARE, "formation"))
    tuning = spec.setdefault("tuning", {})
    tuning.setdefault("budget", {})["evaluations"] = evaluations
    tuning["budget"]["starts"] = 1
    tuning["referenceEvaluations"] = 0
    spec["seed"] = str(seed)
    return spec

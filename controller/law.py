"""The resolved control law that the master sends to a remote controller in CONFIG's "law" field
(docs/protocol.md §4.3), so that an implementation in another language needs neither the design
code nor the trajectory parser: CF's gains, and the reference as absolute-time segments."""
from __future__ import annotations

from .trajectory import trajectory_from_spec


def resolved_reference(spec) -> dict:
    """{"initial": y_d before the first segment, "segments": [[t0, t1, y0, y1], ...]} (s, m).
    A segment with y0 == y1 is a hold; otherwise a quintic move (docs/protocol.md gives the formula)."""
    traj = trajectory_from_spec(spec)
    return {"initial": traj.initial, "segments": [[s.t0, s.t1, s.y0, s.y1] for s in traj.segments]}


def resolved_law(config: dict) -> dict:
    """The "law" object for a controller config (controller.factory's format). For CF: the designed
    gains K_y, K_v, K_a, feedback and u_limit; for every kind: the resolved reference."""
    kind = config.get("controller")
    law = {"controller": kind, "h": config.get("h", 1e-3),
           "reference": resolved_reference(config.get("reference", "paper"))}
    if kind == "cf":
        from .cf import CFSettings, design_cf
        from .model import ControlModel

        settings = CFSettings.from_dict(config.get("settings"))
        d = design_cf(ControlModel.from_dict(config["model"]), settings)
        law.update({"gains": {"K_y": d.K_y, "K_v": d.K_v, "K_a": d.K_a}, "feedback": settings.feedback,
                    "u_limit": float(settings.u_limit)})
    return law

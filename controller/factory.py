"""Build one controller from the JSON-able config dict of docs/architecture.md / docs/controller.md."""
from __future__ import annotations

from .model import ControlModel, ModelError
from .trajectory import trajectory_from_spec, TrajectoryError

CONFIG_KEYS = {"controller", "name", "h", "reference", "model", "settings", "y0", "estimator"}


class ConfigError(ValueError):
    pass


def build_controller(config: dict):
    """-> (controller, info). controller has .output_names and .step(t, meas) -> tuple of floats;
    info is a JSON-able dict with the design (ISMDesign/CFDesign.as_dict())."""
    if not isinstance(config, dict):
        raise ConfigError("config must be a dict")
    extra = set(config) - CONFIG_KEYS
    if extra:
        raise ConfigError(f"config: unknown key(s) {sorted(extra)}; known: {sorted(CONFIG_KEYS)}")
    kind = config.get("controller")
    if kind not in ("ism", "cf"):
        raise ConfigError(f"config.controller must be 'ism' or 'cf', got {kind!r}")
    h = config.get("h", 1e-3)
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not h > 0:
        raise ConfigError(f"config.h must be a positive number of seconds, got {h!r}")
    if "model" not in config:
        raise ConfigError("config.model is required")
    try:
        model = ControlModel.from_dict(config["model"])
    except (TypeError, ModelError) as exc:
        raise ConfigError(f"config.model: {exc}") from None
    reference = trajectory_from_spec(config.get("reference", "paper"))   # TrajectoryError names the entry
    settings = config.get("settings") or {}
    if kind == "ism":
        from .ism import ISMController, ISMSettings, design_ism
        s = ISMSettings.from_dict(settings)
        ctl = ISMController(model, reference, s, h=h)
        design = design_ism(model, s, reference, y0=float(config.get("y0", 0.0))).as_dict()
    else:
        from .cf import CFController, CFSettings
        ctl = CFController(model, reference, CFSettings.from_dict(settings), h=h)
        design = ctl.design.as_dict()
    return ctl, {"controller": kind, "name": config.get("name", kind.upper()), "h": h, "design": design}


__all__ = ["build_controller", "ConfigError", "TrajectoryError", "ModelError"]

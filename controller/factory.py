"""Build one controller from the JSON-able config dict of docs/architecture.md / docs/controller.md."""
from __future__ import annotations

import copy
import json
from collections import OrderedDict

from .model import ControlModel, ModelError
from .trajectory import trajectory_from_spec, TrajectoryError

CONFIG_KEYS = {"controller", "name", "h", "reference", "model", "settings", "y0", "estimator"}


class ConfigError(ValueError):
    pass


# The designs are pure functions of the model, the settings and the reference (15 to 18 ms each:
# the ISM's uncertainty bounds, CF's bisection on the overshoot), and a server that stays up across
# a sweep's runs is asked for the same design run after run. The last few are kept, by their inputs.
_DESIGNS: OrderedDict = OrderedDict()
_DESIGNS_KEPT = 32


def _designed(kind: str, inputs: list, make):
    key = kind + json.dumps(inputs, sort_keys=True, default=repr)
    if key in _DESIGNS:
        _DESIGNS.move_to_end(key)
    else:
        _DESIGNS[key] = make()
        if len(_DESIGNS) > _DESIGNS_KEPT:
            _DESIGNS.popitem(last=False)
    return _DESIGNS[key]


def build_controller(config: dict):
    """-> (controller, info). controller has .output_names and .step(t, meas) -> tuple of floats
    (wrapped with config["estimator"] when it names one); info is a JSON-able dict with the
    design (ISMDesign/CFDesign.as_dict())."""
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
        y0 = float(config.get("y0", 0.0))
        design = copy.deepcopy(_designed("ism", [config["model"], settings, config.get("reference", "paper"), y0],
                                         lambda: design_ism(model, s, reference, y0=y0).as_dict()))
    else:
        from .cf import CFController, CFSettings, design_cf
        s = CFSettings.from_dict(settings)
        cf_design = _designed("cf", [config["model"], settings], lambda: design_cf(model, s))
        ctl = CFController(model, reference, s, h=h, design=cf_design)
        design = cf_design.as_dict()
    from .estimators import with_estimator
    ctl = with_estimator(ctl, {**config, "h": h})  # v, a estimated from y (sensors.measured)
    return ctl, {"controller": kind, "name": config.get("name", kind.upper()), "h": h, "design": design}


__all__ = ["build_controller", "ConfigError", "TrajectoryError", "ModelError"]

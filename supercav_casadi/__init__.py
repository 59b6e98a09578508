"""supercav_casadi: guidance, control and maneuverability of a supercavitating vehicle.

Reference implementation of Yang, Lu & Xu (2023), Machines 11, 845, with the
vehicle written once as CasADi expressions.

The names of :data:`__all__` are the API a notebook needs (docs/api.md)::

    import supercav_casadi as sc
    model = sc.load_model()                     # models/yang2023.toml
    sc.trim(model, 20.0)                        # steady turn at 20 deg/s
    res = sc.simulate(model, sc.load_scenario(yaw_rate=0.35, duration=2.0))
    res.to_pandas(); res.plot(signals=("q",))

They are imported on first use (PEP 562), so ``import supercav_casadi`` loads
neither CasADi, numpy, matplotlib nor pandas.
"""

import importlib

__version__ = "0.1.0"

# name -> the module (relative to this package) that defines it
_LAZY = {
    # vehicle and scenario
    "load_model": "api", "trim": "api",
    "load_params": "params", "VehicleModel": "model",
    "load_scenario": "simulation.scenario", "Scenario": "simulation.scenario",
    "STATE": "layout", "DEFLECTIONS": "layout", "LOG": "simulation.closed_loop",
    # steady turns and simulation
    "max_yaw_rate": "allocation.trim", "TurnTrim": "allocation.trim",
    "simulate": "simulation.runner", "SimResult": "simulation.runner", "SimOptions": "simulation.sim_options",
    "ClosedLoop": "simulation.closed_loop", "FastRunner": "simulation.runner",
    # studies
    "RunOptions": "studies.options",
    "circle": "studies.circle", "disturbed_circle": "studies.circle",
    "sweep": "studies.sweep", "montecarlo": "studies.montecarlo",
    "robustness": "studies.robustness", "RobustnessStudy": "studies.robustness",
    "robustness_scenario": "studies.robustness", "load_uncertainty": "studies.uncertainty",
    "envelope": "studies.envelope", "envelope_study": "studies.envelope", "reproduce": "studies.reproduce",
    "montecarlo_scenario": "studies.presets", "disturbed_scenario": "studies.presets",
    "read_study": "studies.reader",
}


__all__ = ["__version__", *_LAZY]


def __getattr__(name):
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'supercav_casadi' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # once: later look-ups do not come back here
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

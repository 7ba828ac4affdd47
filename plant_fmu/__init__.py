"""The complete electropneumatic plant as an FMI 2.0 co-simulation FMU (see docs/plant.md).

Public API: ``plant_fmu.build`` (build_fmu, ensure_fmu, default_fmu_path),
``plant_fmu.flow_table.chamber_flow_grid``, ``plant_fmu.parameters.DEFAULTS``.
Importing this package is cheap; the submodules load numba only when needed.
"""

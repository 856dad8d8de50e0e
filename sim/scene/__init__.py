"""Scene file (TOML, SI units, z up) read into frozen dataclasses and fully validated.

What a scene is (its tables as dataclasses) is schema.py; every key a file may have, with the
check that reads it (SCHEMA), keys.py; a file read into a scene and checked across its tables,
parse.py; a scene written back (plain tables, TOML), write.py; whether its particles fit this
machine's memory, memory.py. This module is the API the rest of tsim imports."""

from tsim.sim.scene.keys import SCHEMA
from tsim.sim.scene.memory import check_fits_in_memory
from tsim.sim.scene.parse import load_scene, parse_scene
from tsim.sim.scene.schema import (
    INFLOW_FACES,
    MAX_GAUGES,
    MAX_GRAVITY,
    MAX_SOLITARY_RATIO,
    PERIODIC_AXES,
    DomainConfig,
    FluidConfig,
    GaugeConfig,
    InflowConfig,
    RunConfig,
    Scene,
    SceneError,
    SceneWarning,
    SolidConfig,
    TerrainConfig,
    WaterConfig,
    WavemakerConfig,
)
from tsim.sim.scene.write import scene_to_dict, to_toml, with_overrides

__all__ = [
    "INFLOW_FACES",
    "MAX_GAUGES",
    "MAX_GRAVITY",
    "MAX_SOLITARY_RATIO",
    "PERIODIC_AXES",
    "SCHEMA",
    "DomainConfig",
    "FluidConfig",
    "GaugeConfig",
    "InflowConfig",
    "RunConfig",
    "Scene",
    "SceneError",
    "SceneWarning",
    "SolidConfig",
    "TerrainConfig",
    "WaterConfig",
    "WavemakerConfig",
    "check_fits_in_memory",
    "load_scene",
    "parse_scene",
    "scene_to_dict",
    "to_toml",
    "with_overrides",
]

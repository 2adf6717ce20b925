"""Reading and writing: the TOML experiment files, design tables (NPZ/CSV/MAT), the generated C controller.

* :mod:`~swingup.io.config`, :mod:`~swingup.io.config_apparatus`: an experiment file
  (:func:`load_config` -> :class:`ExperimentConfig`), its sections read off dataclasses
  (:mod:`~swingup.io.schema`), the apparatus part of it (:func:`apparatus_setup`);
* :mod:`~swingup.io.tables`: a design's tables written (:func:`write_design`) and read back, checked
  as data (:func:`load_design`, :func:`load_design_csv`);
* :mod:`~swingup.io.c_controller`: the controller as a dependency-free C99 module
  (:func:`write_c_controller`) and its shared-library build (:func:`compile_shared`), with the
  rig-side estimator (:mod:`~swingup.io.c_estimator`, :func:`rig_estimator`);
* :mod:`~swingup.io.fmu`: the controller and the design model as FMI 2.0 co-simulation FMUs
  (:func:`write_controller_fmu`, :func:`write_plant_fmu`);
* :mod:`~swingup.io.plant_file`: a user's plant file (:func:`load_plant_file`; it is code and runs).
"""

from .._util.outputs import verify_manifest
from .c_controller import BASE_FLAGS, CModule, compile_shared, write_c_controller
from .c_estimator import RIG_ESTIMATORS, RigEstimator, rig_estimator
from .config import BUILTIN_SECTIONS, ExperimentConfig, load_config, register_section, transcription_schema
from .config_apparatus import (
    apparatus_requested,
    apparatus_setup,
    refresh_apparatus_sections,
    scenario_from_config,
    uncertainty_from_config,
)
from .fmu import FmuFile, write_controller_fmu, write_plant_fmu
from .plant_file import PlantFile, load_plant_file
from .robust_presets import ROBUST_PRESETS, robust_preset_config
from .schema import Schema, schema_of
from .tables import CsvTables, DesignTables, load_design, load_design_csv, write_design

__all__ = [
    # experiment files
    "load_config",
    "ExperimentConfig",
    "register_section",
    "BUILTIN_SECTIONS",
    "transcription_schema",
    "schema_of",
    "Schema",
    "apparatus_setup",
    "apparatus_requested",
    "scenario_from_config",
    "uncertainty_from_config",
    "ROBUST_PRESETS",
    "robust_preset_config",
    "refresh_apparatus_sections",
    # design tables
    "write_design",
    "load_design",
    "load_design_csv",
    "DesignTables",
    "CsvTables",
    "verify_manifest",
    # the C controller
    "write_c_controller",
    "CModule",
    "compile_shared",
    "BASE_FLAGS",
    "rig_estimator",
    "RigEstimator",
    "RIG_ESTIMATORS",
    # FMUs
    "write_controller_fmu",
    "write_plant_fmu",
    "FmuFile",
    # user plants
    "load_plant_file",
    "PlantFile",
]

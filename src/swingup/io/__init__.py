"""Reading and writing: the TOML experiment files, design tables (NPZ/CSV/MAT), the generated C controller.

* :mod:`~swingup.io.config`, :mod:`~swingup.io.config_apparatus`: an experiment file
  (:func:`load_config` -> :class:`ExperimentConfig`), its sections read off dataclasses
  (:mod:`~swingup.io.schema`), the apparatus part of it (:func:`apparatus_setup`);
* :mod:`~swingup.io.tables`: a design's tables written (:func:`write_design`) and read back, checked
  as data (:func:`load_design`, :func:`load_design_csv`);
* :mod:`~swingup.io.c_controller`: the controller as a dependency-free C99 module
  (:func:`write_c_controller`) and its shared-library build (:func:`compile_shared`).
"""

from .._util.outputs import verify_manifest
from .c_controller import BASE_FLAGS, CModule, compile_shared, write_c_controller
from .config import BUILTIN_SECTIONS, ExperimentConfig, load_config, register_section, transcription_schema
from .config_apparatus import (
    apparatus_requested,
    apparatus_setup,
    refresh_apparatus_sections,
    scenario_from_config,
    uncertainty_from_config,
)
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
]

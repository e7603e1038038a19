"""Model files: the TOML schema, validation, presets, and the engine that steps a model."""

from .engine import Engine
from .paramtable import ParamTable
from .spec import BlockSpec, ModelSpec, load_model, parse_model

__all__ = ["BlockSpec", "Engine", "ModelSpec", "ParamTable", "load_model", "parse_model"]

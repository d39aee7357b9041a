"""Typed, validated configuration models loaded from YAML files under ``configs/``."""

from service.config.base import StrictModel, load_yaml_model

__all__ = ["StrictModel", "load_yaml_model"]

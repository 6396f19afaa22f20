"""Helpers for frozen, validated config dataclasses and key=value overrides."""

import argparse
import dataclasses
import json
from typing import Any


class ConfigError(ValueError):
    """An invalid configuration value; the message is one line naming the problem."""


class OneLineParser(argparse.ArgumentParser):
    """argparse that raises ConfigError (one line) instead of printing usage and exiting."""

    def error(self, message):
        raise ConfigError(message)


def check(condition: bool, message: str) -> None:
    """Raise ``ConfigError(message)`` unless ``condition``."""
    if not condition:
        raise ConfigError(message)


def parse_value(text: str, current: Any) -> Any:
    """Parse a command-line override string into the type of ``current``."""
    if isinstance(current, bool):
        low = text.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"expected a boolean, got {text!r}")
    if isinstance(current, int):
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"expected an integer, got {text!r}") from None
    if isinstance(current, float):
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"expected a number, got {text!r}") from None
    if isinstance(current, tuple):
        try:
            value = json.loads(text if text.startswith("[") else f"[{text}]")
        except json.JSONDecodeError:
            if all(isinstance(v, str) for v in current):    # a list of names: a,b,c
                return tuple(v.strip() for v in text.split(",") if v.strip())
            raise ConfigError(f"expected a comma-separated list, got {text!r}") from None
        return tuple(value)
    if current is None:
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    return text


def replace_checked(cfg: Any, **overrides: Any) -> Any:
    """``dataclasses.replace`` that names an unknown field instead of a TypeError; a dict
    value for a dataclass field replaces that group's fields (``rewards={"lin_vel": 2.0}``)."""
    names = {f.name for f in dataclasses.fields(cfg)}
    for key in overrides:
        if key not in names:
            raise ConfigError(f"unknown {type(cfg).__name__} key {key!r}")
    nested = {k: replace_checked(getattr(cfg, k), **v) for k, v in overrides.items()
              if isinstance(v, dict) and dataclasses.is_dataclass(getattr(cfg, k))}
    return dataclasses.replace(cfg, **{**overrides, **nested})


def fields_dict(cfg: Any) -> dict:
    """``{name: value}`` of a config dataclass's own fields (not recursive): its overrides."""
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}


def to_dict(cfg: Any) -> dict:
    """A JSON-friendly dict of a (possibly nested) config dataclass."""
    return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))

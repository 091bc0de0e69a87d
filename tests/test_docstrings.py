"""Every public module, class and function of the library has a docstring (python-control style)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import tiltquad_px4


def _modules():
    for info in pkgutil.walk_packages(tiltquad_px4.__path__, "tiltquad_px4."):
        if info.name.endswith("__main__"):
            continue
        yield importlib.import_module(info.name)


def test_public_api_is_documented():
    missing = []
    for mod in _modules():
        if not (mod.__doc__ or "").strip():
            missing.append(mod.__name__)
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if mod.__name__.startswith("tiltquad_px4.cli.") and (
                    name == "register" or name.startswith("cmd_")):
                continue  # argparse wiring and handlers: the commands document them in --help
            if not (inspect.getdoc(obj) or "").strip():
                missing.append(f"{mod.__name__}.{name}")
    assert not missing, "undocumented: " + ", ".join(missing)

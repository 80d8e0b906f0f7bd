"""The library API reads with help(): every public name and its public methods have a docstring."""

from __future__ import annotations

import inspect

import pytest

import geometry
import tracker
import vo_front
from vo_front.config import VOConfig
from vo_front.frontend import Frontend


def _public(module):
    for name in module.__all__:
        obj = getattr(module, name)
        yield f"{module.__name__}.{name}", obj
        if inspect.isclass(obj) and not issubclass(obj, BaseException):
            for attr, member in vars(obj).items():
                wrapped = isinstance(member, property | classmethod | staticmethod)
                if not attr.startswith("_") and (inspect.isfunction(member) or wrapped):
                    yield f"{module.__name__}.{name}.{attr}", getattr(obj, attr)


@pytest.mark.parametrize("module", [vo_front, tracker, geometry], ids=lambda m: m.__name__)
def test_every_public_name_has_a_docstring(module):
    missing = [name for name, obj in _public(module) if not inspect.getdoc(obj)]
    assert not missing, missing


def test_help_renders_the_main_entry_points():
    for obj in (Frontend, Frontend.process, VOConfig, VOConfig.override, tracker.create_tracker):
        text = inspect.getdoc(obj)
        assert text and len(text.split()) >= 5, obj

"""Shared helpers for the tests: small scenes built from dicts."""

import pytest

from tsim.sim.scene import parse_scene


def make_scene(**tables):
    """A Scene from TOML-like tables, e.g. make_scene(run={...}, fluid={...}, water=[{...}])."""
    return parse_scene(tables)


@pytest.fixture
def scene_factory():
    return make_scene

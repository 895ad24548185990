"""What the sequence tests share: bundled sequences (a walk, a hands-on-hips sway), with fast solver settings."""
from functools import lru_cache

from solver.options import preset_options
from solver.segmentation import load_segmentation
from solver.io.sequences import load_sequence_case
from solver.solve.transfer import prepare_template

from service_helpers import REPO

SEQUENCES = REPO / "examples" / "sequences"
WALK = SEQUENCES / "walk_thin_to_big"
SWAY = "hands_on_hips_sway_big_to_thin"
# few iterations: these tests check the mechanics (warm starts, pins, filter, chunks), not the solver's quality
FAST = dict(max_iterations=6, min_iterations=6)


@lru_cache
def bundled(name: str):
    return load_sequence_case(SEQUENCES / name)


@lru_cache
def bundled_template(name: str, **overrides):
    c = bundled(name)
    seg = load_segmentation(c.segmentation, len(c.source_rest), c.faces)
    return prepare_template(c.source_rest, c.target_rest, c.faces, seg, preset_options("default", **{**FAST, **overrides}))


def walk():
    return bundled(WALK.name)


def walk_template(**overrides):
    return bundled_template(WALK.name, **overrides)

"""What the sequence tests share: a short walk from the bundled sequences, with fast solver settings."""
from functools import lru_cache

from solver.options import preset_options
from solver.segmentation import load_segmentation
from solver.sequence_io import load_sequence_case
from solver.transfer import prepare_template

from service_helpers import REPO

WALK = REPO / "examples" / "sequences" / "walk_thin_to_big"
# few iterations: these tests check the mechanics (warm starts, pins, filter, chunks), not the solver's quality
FAST = dict(max_iterations=6, min_iterations=6)


@lru_cache
def walk():
    return load_sequence_case(WALK)


@lru_cache
def walk_template(**overrides):
    c = walk()
    seg = load_segmentation(c.segmentation, len(c.source_rest), c.faces)
    return prepare_template(c.source_rest, c.target_rest, c.faces, seg, preset_options("default", **{**FAST, **overrides}))

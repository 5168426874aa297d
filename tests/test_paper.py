import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.paper import PAPER_SECTION5_FACETS, square_peg_three_point
from pipeline.projection import ktuple_candidates, project, verify_projection
from pipeline.testing import assert_same_region


@pytest.mark.parametrize("variant, independent", [("text", 66), ("printed", 85)])
def test_section5_counters(variant, independent):
    # NOTES.md: 66 of the 126 4-tuples have independent normals with the constraints as stated in
    # the text (what the paper reports); the printed matrix (5) gives 85.
    P, A = square_peg_three_point(variant=variant)
    _, _, counters = ktuple_candidates(P.normals, P.offsets, A)
    assert counters["tuples"] == 126
    assert counters["independent"] == independent


@pytest.mark.parametrize("f_min", [0.0, 0.5])
def test_section5_exact_image(f_min):
    P, A = square_peg_three_point(f_min=f_min)
    regions = {m: project(P, A, method=m) for m in ("ktuple", "dd", "block")}
    for m in ("ktuple", "block"):
        assert_same_region(regions[m].region, regions["dd"].region, 1e-7, what=m)
    region = regions["dd"].region
    assert verify_projection(P, None, A, region)["ok"]
    assert region.eq_normals.shape[0] == 0 and region.normals.shape[0] == 5
    # The paper's two facets appear among the exact ones with the Fx and Fz coefficients negated
    # (docs/paper_reproduction.md); literally as printed, neither is valid for this image.
    flip = np.array([-1.0, 1.0, -1.0, 1.0, 1.0, 1.0])
    paper = PAPER_SECTION5_FACETS / np.linalg.norm(PAPER_SECTION5_FACETS, axis=1)[:, None]
    for facet in paper:
        assert np.abs(region.normals - facet * flip).max(axis=1).min() < 1e-3
        assert region.support(facet) > 0  # the printed inequality facet . w <= 0 cuts the image


def test_section5_ktuple_stats_are_reported(section5):
    P, A = section5
    stats = project(P, A, method="ktuple").stats
    assert stats["tuples"] == 126 and stats["independent"] == 66
    assert stats["boundary"] >= stats["distinct"] >= stats["irredundant"] == 5


def test_bad_parameters():
    with pytest.raises(InputError, match="mu must be a positive finite number"):
        square_peg_three_point(mu=-1)
    with pytest.raises(InputError, match="f_min < f_max"):
        square_peg_three_point(f_min=2.0, f_max=1.0)
    with pytest.raises(InputError, match="variant"):
        square_peg_three_point(variant="scan")

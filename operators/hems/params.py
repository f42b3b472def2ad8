"""Parameters of the hem-element grasp detector (paper 000): one dataclass for every stage.

Extraction (sec. III-A, :mod:`.elements`), description (sec. V-A/B, :mod:`.description`), matching
(:mod:`.matching`), voting (sec. IV-C, :mod:`.voting`) and the output of :mod:`.core` read their
fields from the same :class:`HemParams`; the learning database stores it as JSON
(:mod:`.database`), so a database is always queried with the parameters it was built with.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class HemParams:
    """Parameters of extraction, description and voting.

    Choices where the paper is silent are documented per field.
    """

    # --- sec. III-A extraction
    fill_dropouts_px: int = 5
    """Missing pixels with valid pixels in this window take the farthest of them (dropouts on a
    surface become that surface; structured-light shadow bands beside a jump become the far
    side) before the jump test; larger holes stay missing and count as far."""
    median_filter_px: int = 5
    """Median filter of the filled depth against sensor noise and quantisation (0 = off)."""
    support_plane: bool = True
    """Fit the dominant plane (table, bin bottom) by RANSAC and only keep hem pixels higher than
    ``support_margin_m`` above it; a neighbour that is not above it counts as far.  Removes the
    support's own edges and sensor noise on it, and finds the cloth border even where the cloth is
    thinner than ``jump_threshold_m``.  Skipped when no plane holds 20 % of the points."""
    support_margin_m: float = 0.0025
    """Above the 99th percentile of filtered xtion noise on the table at 1.1 m (2.0-2.4 mm) and
    below the height of a flat towel on it (sim: 3-4 mm); the mask is opened and closed 3x3."""
    support_inlier_m: float = 0.005
    cloth_mask: str = "layer"
    """How the cloth is told from its support. ``"plane"``: pixels higher than ``support_margin_m``
    above the RANSAC plane (right for ideal sensors). ``"layer"`` (default): the height above the
    plane minus the table's own residual (the low-frequency distortion of a Kinect-class sensor,
    ``layer_background``, fitted to table pixels), smoothed by ``layer_smooth_m``, thresholded with
    hysteresis (seeds above ``layer_seed_m``, grown over ``layer_grow_m``), holes filled, components
    under ``min_cloth_area_m2`` dropped; ``layer_rounds`` + 1 rounds, each fitting the table
    without the cloth found before.
    A single 2-4 mm towel layer is about one quantisation step at 1 m: a per-pixel margin cannot see
    it through the sensor's correlated noise and distortion (docs/experiments/hems.md)."""
    layer_smooth_m: float = 0.015
    layer_seed_m: float = 0.0026
    layer_grow_m: float = 0.0016
    layer_background_m: float = 0.04
    layer_rounds: int = 3
    layer_background: str = "model"
    """The table's residual under the cloth: ``"model"`` a cubic in (u, v) plus a median per column
    (the distortion's smooth part and its vertical bands), fitted to table pixels; ``"blur"`` a
    Gaussian of ``layer_background_m`` over table pixels (absorbs the inside of a flat single layer
    it has not yet found: tuning scenes 81.1 / 74.5 % against 82.1 / 79.5 % of elements on the
    outline, hand / bath towels; docs/experiments/hems.md)."""
    layer_init_seed_m: float = 0.0052
    min_cloth_area_m2: float = 0.01
    min_cloth_fraction_of_largest: float = 0.5
    """Cloth components smaller than this fraction of the largest are dropped (0 = keep all). 0.5:
    one towel on a table; the sensor's distortion bands make smaller blobs (tuning scenes: 78.9 ->
    81.1 % hand towel, 74.2 -> 74.5 % bath towel of the elements on the outline)."""
    neighbour_offset_px: int = 2
    """Depth is compared with the 8 neighbours this many pixels away."""
    jump_threshold_m: float = 0.007
    """A neighbour is 'far' when it is deeper by more than this (or has no data).  7 mm, two
    quantisation steps of a Kinect-class sensor at 1.1 m: at 4 mm the correlated noise of one step
    makes interior hem pixels (placed towels, realistic xtion: 66.9 % of elements on the outline at
    7 mm vs 64.5 % at 4 mm, same scenes; docs/experiments/hems.md)."""
    min_far_neighbours: int = 3
    """'Several': a pixel is a hem pixel when at least this many of its 8 neighbours are far."""
    sphere_diameter_m: float = 0.012
    """'A dozen millimetre' sphere around each element for the ellipsoid fit."""
    min_sphere_points: int = 6
    element_spacing_m: float = 0.01
    """Hem pixels are thinned greedily (most far neighbours first) so that no two elements are
    closer than this; gives ~100-250 elements for a 0.4 x 0.3 m towel."""
    max_elements: int = 400
    """Hard cap (evenly strided over the voxel order) to bound the pair count."""

    # --- sec. V-A / V-B description
    alpha_per_m: float = 10.0
    """Weight of position against angle in the posture vector: 0.1 m counts like 1 rad."""
    n_clusters: int = 200
    """k of the k-means representation (sec. V-B); 0 = no clustering (the 'original')."""
    max_pairs_for_clustering: int = 6000
    """The ordered pairs are randomly subsampled (seeded) to this many before k-means.  With
    ``kmeans_max_iter`` = 5 this is 0.07 s CPU at k = 1000 instead of 0.69 s (20000 pairs, 20
    iterations); 120 synthetic leave-one-out queries, k = 1000: best 5 / best 3 75.8 / 65.0 %
    against 68.3 / 63.3 % (within query noise; docs/experiments/hems.md)."""
    kmeans_seed: int = 0
    kmeans_max_iter: int = 5
    coarse_clusters: int = 50
    """Size of the coarse descriptor stored per learning sample for the shortlist."""
    match_shortlist: int = 16
    """Samples scored exactly after the coarse pass (0 = score every sample exactly)."""

    # --- sec. IV-C voting
    vote_position_sigma_m: float = 0.015
    vote_angle_sigma_rad: float = 0.5
    vote_exclude_radius_m: float = 0.05
    """Learning elements C_k this close to a grasp point do not vote: their proposals land next to
    the proposing element itself and carry no shape information."""
    vote_pair_consistency: bool = True
    """A proposal counts as sqrt(w_i w_j): both tentative grasp frames must match (see voting)."""
    max_voters: int = 300
    """Learning elements C_k used for voting (evenly strided) to bound N_in x N_k proposals."""

    # --- transfer of the grasp points (method vote)
    transfer: str = "vote"
    """How the retrieved sample's grasp points reach the input: ``vote`` (eq. 8, the paper: the
    most similar sample's grasp transforms relative to single elements vote, :mod:`.voting`);
    ``local`` (beyond the paper: each grasp point mapped by a rigid fit of the sample's elements
    within ``local_radius_m`` of it, over the ``local_samples`` most similar samples,
    :mod:`.transfer`)."""
    local_samples: int = 8
    """Most similar learning samples (eq. 9, among the shortlist) whose mapped points vote.  Dev half
    of the placed towels (78 queries, R 0.1 m): 4 / 8 / 16 samples 15.4 / 21.8 / 25.6 % best 5 at
    0.4 / 0.9 / 1.7 s CPU (docs/experiments/hems.md)."""
    local_radius_m: float = 0.25
    """Learning elements within this of a grasp point form the neighbourhood that is fitted.  Dev half:
    0.06 / 0.10 / 0.15 / 0.20 / 0.25 m 12.8 / 21.8 / 26.9 / 32.1 / 32.1 % best 5 (the last two with
    ``local_min_inlier_fraction`` 0.1): a corner's own L fits every bend of the outline; more of the towel
    tells the corners apart, and folds then cost inliers."""
    local_min_elements: int = 4
    """Fewer neighbourhood elements: the grasp point gets ``few_sample_elements``."""
    local_inlier_m: float = 0.02
    """A moved neighbourhood element is an inlier within this of an input element (ICP gathers at 2x).
    Dev half, R 0.1 m: 1.2 / 2 / 3 cm 21.8 (20 queries) / 21.8 / 14.1 % best 5."""
    local_normal_max_rad: float = 1.0
    """... and when its moved normal is within this of that element's (27 deg median normal noise)."""
    local_min_inlier_fraction: float = 0.1
    """A mapped point needs at least this two-sided score (:func:`.transfer._overlap`).  At 0.2 and R
    0.25 m most grasp points got ``no_match`` (dev half 2.6 % best 5; 0.1: 32.1 %)."""
    local_seeds: int = 3
    """Learning elements nearest the grasp point that seed hypotheses (against every input element)."""
    local_spin_steps: int = 5
    local_spin_rad: float = 0.8
    """Each seed is tried with this many spins about the input element's z in [-spin, spin]: single
    element frames are off by a median 49 deg across images."""
    local_score_points: int = 0
    """Hypotheses are scored on at most this many neighbourhood elements, strided (0 = all); the
    refined ones always on all.  Dev half, R 0.15 m: 16 / 32 / all 16.7 / 21.8 / 26.9 % best 5 at
    0.33 / 0.43 / 1.3 s CPU: the subset loses the hypotheses that fit the whole neighbourhood."""
    local_refine: int = 4
    """Best hypotheses (distinct landing points) refined by ICP and kept as alternatives."""
    local_icp_rounds: int = 3
    local_pair_mode: str = "distance"
    """Dev half, R 0.15 m, 16 scored points: ``distance`` 16.7 %, ``motion`` (sigma 5 cm) 15.4 % best 5."""
    local_pair_sigma_m: float = 0.03
    """A sample's two mapped points must agree with the sample (Gaussian of this): ``distance`` keeps
    the grasp distance, ``motion`` asks each point's fitted motion to carry the other point too
    (:func:`.transfer.best_pair`)."""
    local_vote_sigma_m: float = 0.015
    """A mapped point votes for input elements with a Gaussian of this width."""

    # --- method
    method: str = "vote"
    """``vote``: the paper's retrieval of the most similar learning sample and voting (sec. IV-V);
    ``learned``: the pair scorer of :mod:`.scorer` over the same hem elements (needs a model)."""

    # --- output
    n_candidates: int = 5
    candidate_separation_m: float = 0.03
    min_elements: int = 4

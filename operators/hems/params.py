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
    neighbour_offset_px: int = 2
    """Depth is compared with the 8 neighbours this many pixels away."""
    jump_threshold_m: float = 0.004
    """A neighbour is 'far' when it is deeper by more than this (or has no data)."""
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

    # --- method
    method: str = "vote"
    """``vote``: the paper's retrieval of the most similar learning sample and voting (sec. IV-V);
    ``learned``: the pair scorer of :mod:`.scorer` over the same hem elements (needs a model)."""

    # --- output
    n_candidates: int = 5
    candidate_separation_m: float = 0.03
    min_elements: int = 4

"""Hem elements and relational shape description for towel grasp points (paper 000, issue 8).

Modules
-------
``core``      pure numpy/scipy/scikit-learn: :func:`core.extract_hem_elements` (sec. III-A),
              :func:`core.posture_vectors` (eq. 2, sec. V-A), :func:`core.cluster_postures`
              (sec. V-B), :func:`core.shape_similarity` / :func:`core.match_sample` (eqs. 7, 9, 10),
              :func:`core.vote_grasp_likelihood` (sec. IV-C, eq. 8), :class:`core.HemGraspDetector`
              -> :class:`core.HemGraspResult`.
``database``  automatic labels from the sim's ground truth, ``train(data_dir, params) -> Database``,
              ``save_database`` / ``load_database`` (one ``.npz``, format in the module docstring);
              CLI ``python -m operators.hems.database DATA_DIR OUT.npz --k 200``.
Seeded folded-towel scenes in the sim's file layout, for tests: ``evaluation.hems.scenes``.
``node``      the shell ``HemGrasps`` (inputs ``depth``, ``camera_info``; outputs ``grasps``,
              ``likelihood``, ``elements``, ``match``; param ``database``).

The leave-one-out evaluation (paper 000's Table I) and its physics judge are in ``evaluation.hems``
(``laundry eval hems --data DIR``).

Usage::

    from operators.hems.core import HemGraspDetector
    from operators.hems.database import load_database
    det = HemGraspDetector(load_database("hems_db.npz"))
    res = det.detect(depth_m, K)          # never raises; res.status in ok, no_hem_elements,
                                          # too_few_hem_elements, empty_database
    res.grasp_poses, res.grasp_scores     # (<=5, 4, 4) camera frame, ranked; likelihood in [0, 1]
"""

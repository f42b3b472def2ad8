"""Hem elements and relational shape description for towel grasp points (paper 000, issue 8).

Modules
-------
``core``         :class:`core.HemGraspDetector` -> :class:`core.HemGraspResult`: the stages below
                 composed into one call that never raises; re-exports the stages' public names.
``params``       :class:`params.HemParams`, the parameters of every stage (units in the names).
``elements``     :func:`elements.extract_hem_elements` (sec. III-A, Fig. 4): depth preparation,
                 support plane, hem pixels, one 4x4 frame per hem element.
``description``  :func:`description.posture_vectors` (eq. 2, sec. V-A),
                 :func:`description.cluster_postures` (sec. V-B), :func:`description.describe_shape`.
``matching``     :func:`matching.shape_similarity` / :func:`matching.match_sample` (eqs. 7, 9, 10)
                 with the coarse shortlist.
``voting``       :func:`voting.vote_grasp_likelihood` (sec. IV-C, eq. 8), likelihood image, candidates.
``frames``       rigid-frame maths (inversion, geodesic angle, quaternions, roll-pitch-yaw).
``database``     :class:`database.Database` (the learning data in memory), automatic labels from
                 the sim's ground truth, ``train(data_dir, params) -> Database``, ``save_database`` /
                 ``load_database`` (one ``.npz``, format in the module docstring);
                 CLI ``python -m operators.hems.database DATA_DIR OUT.npz --k 200``.
``node``         the shell ``HemGrasps`` (inputs ``depth``, ``camera_info``; outputs ``grasps``,
                 ``likelihood``, ``elements``, ``match``, ``status``; params ``database``, ``method``, ``model``).

Seeded folded-towel scenes in the sim's file layout, for tests: ``evaluation.hems.scenes``.

The leave-one-out evaluation (paper 000's Table I) and its physics judge are in ``evaluation.hems``
(``laundry eval hems --data DIR``).

Usage::

    from operators.hems.core import HemGraspDetector
    from operators.hems.database import load_database
    det = HemGraspDetector(load_database("hems_db.npz"))
    res = det.detect(depth_m, K)          # never raises; res.status in ok, bad_input, no_valid_depth,
                                          # no_cloth, no_hem_elements, too_few_hem_elements,
                                          # empty_database, no_model
    res.grasp_poses, res.grasp_scores     # (<=5, 4, 4) camera frame, ranked; likelihood in [0, 1]
"""

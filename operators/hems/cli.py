"""``laundry hems train --data DIR -o DB [--k K]``: build the learning database (paper 000, sec. V-B);
``laundry hems train-scorer --data DIR -o MODEL``: train the pair scorer (``method: learned``)."""

from __future__ import annotations


def cmd_train(args) -> int:
    from .database import main

    main([args.data, args.out] + (["--k", str(args.k)] if args.k is not None else []))
    return 0


def cmd_train_scorer(args) -> int:
    from .scorer import main

    main([*args.data, args.out, "--seed", str(args.seed)])
    return 0


def register(sub) -> None:
    h = sub.add_parser("hems", help="towel grasp points (paper 000): learning database")
    hs = h.add_subparsers(dest="hems_verb", metavar="VERB")
    hs.required = True
    t = hs.add_parser("train", help="label simulated scenes and build the learning database (.npz)")
    t.add_argument("--data", required=True, help="scenes from `laundry sim generate --scene table`")
    t.add_argument("-o", "--out", required=True, help="database file to write (.npz)")
    t.add_argument("--k", type=int, default=None, help="k-means clusters per image (default: HemParams.n_clusters)")
    t.set_defaults(func=cmd_train)
    s = hs.add_parser("train-scorer", help="train the pair scorer of method learned on simulated scenes (.npz)")
    s.add_argument("--data", required=True, nargs="+", help="folders of scenes from `laundry sim generate --scene table`")
    s.add_argument("-o", "--out", required=True, help="model file to write (.npz)")
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=cmd_train_scorer)

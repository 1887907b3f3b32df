"""Defaults shared by the Python API and the command line (no heavy imports: the CLI reads them at start-up).

``grasp`` (the library's job) verifies its grasp by touch by default, without the spread term: on the held-out
benchmark (``scripts/bench_hold.py``, two seeds) with the shipped library the verify touches alone hold on 33 of 36
held-out grasps, with the spread term 28 (library v1 with it, the earlier default: 26). Each verify round whose
fingers disagree also closes the hand four times beside the grasp, 10 mm away (the table stopping them as the
object does): the contacts end 2.4-2.6 mm from the real surface instead of 4.0-4.2 mm (medians over 36 held-out
grasps, seeds 0-1 and 2-3), and 65 of 72 held-out grasps hold against 64 (those runs before the carry's fewer
retries, ``CARRY_RETRY_UNTIL``; with them 64 of 72 hold, 2.6 mm). ``plan`` and ``transfer`` keep the mean shape's objective and no verify touches unless asked (not
benchmarked with them); asked, their rounds close beside the grasp too.
"""

#: verify touches before the library's grasp is committed (the hand closes at it on the object)
GRASP_VERIFY_TOUCHES = 3
#: closings beside the grasp in each verify round whose fingers disagree (``verify_grasp``'s ``side_closings``), the
#: palm moved VERIFY_SIDE_OFFSET metres; their contacts pin the estimate around the grasp's, where its carry moves them
VERIFY_SIDE_CLOSINGS = 4
VERIFY_SIDE_OFFSET = 0.01
#: the most side closings a round makes (one per palm shift of ``verify.SIDE_SHIFTS``)
VERIFY_SIDE_CLOSINGS_MAX = 4
#: weight of the GP's positional spread at the contacts in the library grasp's objective (off: on the shipped
#: library's carried grasps the term pulls contacts toward the seen side until some are no longer force closed)
GRASP_SPREAD_WEIGHT = 0.0
#: the spread term's weight where it is turned on (``--spread-weight``; the benchmarks' "spread" variants)
SPREAD_WEIGHT = 0.01
#: posterior samples of the estimate over which the library grasp's probability of force closure is reported
GRASP_RISK_SAMPLES = 32
#: how a library carry settles a prototype's grasps on the aligned prototype: each with the pad texels its grasp type
#: makes contact with (``"own"``, a build's default), or with the texels nearest that surface (``"nearest"``, how a
#: library that does not record the choice was built; a grasp's contacts then move 4-32 mm before the carry starts, a
#: precision grasp's fingertip contacts to the flat of its pads)
CARRY_TEXELS = ("own", "nearest")
#: which of the prototype's grasps the library's carry retries at the end of its path (t = 1) where some fail the
#: success rule: once one succeeds there, only those whose Q is above the best successful one's (``"better"``; only
#: the best grasp of the batch is kept, by Q), or every one (``"all"``: how the build carries them, each grasp's
#: outcome counting there, and ``grasp(rank_by_posterior=True)``, which keeps another than the highest Q). The steps
#: before t = 1 retry every failed grasp either way.
CARRY_RETRY_UNTIL = "better"
#: the SDH's grasp types, in the planner's order (:data:`graspmoduli.hands.sdh.GRASP_TYPES` has their contacts)
SDH_GRASP_TYPES = ("three_finger", "precision", "power", "pinch")

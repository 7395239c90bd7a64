"""Hand-made per-frame records with known answers, shared by the fusion and evaluation tests."""

import numpy as np
import pandas as pd

from uavfuse.records.paired import pair_records
from uavfuse.records.schema import COLUMNS, validate_records


def make_records(rows, sequence="seq"):
    """Records from (gt_box or None, det: (box, b_uav, b_bg, sigma2, objectness) or None) per frame."""
    table = []
    for t, (gt, det) in enumerate(rows):
        row = dict.fromkeys(COLUMNS, np.nan)
        row.update(sequence=sequence, frame=t, frame_w=100, frame_h=80, TC_tier=None)
        row.update({a: pd.NA for a in ("TC", "FM", "SV", "LI", "LR", "OV", "OC")})
        row["gt_exist"] = gt is not None
        if gt is not None:
            row.update(gt_x=gt[0], gt_y=gt[1], gt_w=gt[2], gt_h=gt[3])
        row["detected"] = det is not None
        if det is None:
            row.update(evidence_uav=0.0, evidence_bg=0.0, b_uav=0.0, b_bg=0.0, u=1.0, sigma2=np.inf)
        else:
            box, b_uav, b_bg, sigma2, obj = det
            row.update(box_x=box[0], box_y=box[1], box_w=box[2], box_h=box[3], b_uav=b_uav, b_bg=b_bg)
            row.update(u=1.0 - b_uav - b_bg, sigma2=sigma2, objectness=obj, confidence=obj * b_uav)
            row.update(evidence_uav=2 * b_uav / (1 - b_uav - b_bg), evidence_bg=2 * b_bg / (1 - b_uav - b_bg))
            row.update(var_x=1.0, var_y=1.0, var_w=1.0, var_h=1.0)
        table.append(row)
    return validate_records(pd.DataFrame(table), "hand-made")


def theta_frames(fp_uncertainty):
    """Paired frames with an interior θ_cls optimum: an IR true detection at u = 0.32, then an IR false
    positive on an absent frame at u = ``fp_uncertainty`` (RGB detects nothing). ``ir``'s Acc is 0.3 for
    θ ≤ 0.32 (a miss: 0.5 − 0.2 penalty), 1 for θ in (0.32, fp_uncertainty], 0.5 above."""
    fp_belief = 1.0 - 0.08 - fp_uncertainty
    ir = make_records([(GT, (GT, 0.6, 0.08, 0.02, 0.9)), (None, (GT, fp_belief, 0.08, 0.02, 0.9))])
    return pair_records({"infrared": ir, "visible": make_records([(GT, None), (None, None)])})


GT = (10.0, 10.0, 10.0, 10.0)
SHIFT = (15.0, 10.0, 10.0, 10.0)  # IoU with GT = 50/150 = 1/3

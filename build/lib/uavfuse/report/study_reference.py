"""The study's published headline numbers (``seed-study.tex``, Results), for ``vs_study`` and Table 1.

Each entry: (table, split, method, metric) → the published mean (the study's mean over seeds 0–2 on
the real Anti-UAV RGB-T benchmark). EDTC / EDTC* (Zhu et al. 2023) are thermal-only detect-track
results under another protocol, quoted by the study as reference rows of Table 1 (test Acc).
"""

from __future__ import annotations

PUBLISHED_REFERENCES = {"EDTC": 0.617, "EDTC*": 0.634}  # test Acc, thermal only, det+track
REFERENCE_NOTE = "published; other protocol"

_TABLE1 = {  # split → method → (mIoU, Acc)
    "val": {
        "ir": (0.765, 0.732),
        "rgb": (0.782, 0.730),
        "abf": (0.806, 0.779),
        "dbf": (0.806, 0.779),
        "naive": (0.806, 0.779),
        "gated": (0.806, 0.779),
        "dms": (0.804, 0.777),
    },
    "test": {
        "ir": (0.664, 0.604),
        "rgb": (0.660, 0.598),
        "abf": (0.717, 0.670),
        "dbf": (0.717, 0.670),
        "naive": (0.717, 0.670),
        "gated": (0.717, 0.670),
        "dms": (0.717, 0.669),
    },
}
_TABLE3 = {  # split → method → (ECE, presence AUROC)
    "val": {
        "ir": (0.0213, 0.8770),
        "rgb": (0.0333, 0.7777),
        "abf": (0.0218, 0.7557),
        "dbf": (0.0218, 0.7558),
        "naive": (0.0305, 0.7621),
        "gated": (0.0225, 0.7156),
    },
    "test": {
        "ir": (0.0815, 0.9084),
        "rgb": (0.0574, 0.9115),
        "abf": (0.0572, 0.8916),
        "dbf": (0.0572, 0.8916),
        "naive": (0.0547, 0.8919),
        "gated": (0.0584, 0.8577),
    },
}
_TABLE5 = {  # val, method → (AUROC of u_fused, AUROC of σ̂²) for IoU < 0.5 failures
    "ir": (0.757, 0.560),
    "rgb": (0.657, 0.748),
    "dbf": (0.626, 0.739),
    "abf": (0.626, 0.739),
    "naive": (0.635, 0.739),
    "gated": (0.676, 0.739),
}
_TABLE7 = {  # method → (FPS val, FPS test), NVIDIA A100
    "ir": (82.56, 81.05),
    "rgb": (77.16, 77.75),
    "naive": (38.39, 40.69),
    "abf": (38.98, 39.30),
    "dbf": (39.67, 40.01),
    "dms": (39.13, 39.99),
    "gated": (38.83, 38.49),
}


def headline_numbers() -> list[dict[str, object]]:
    """Rows ``table, split, method, metric, study`` of every headline number."""
    rows: list[dict[str, object]] = []
    for split, methods in _TABLE1.items():
        for method, (miou, acc) in methods.items():
            rows += [
                {"table": "Table 1", "split": split, "method": method, "metric": "miou", "study": miou},
                {"table": "Table 1", "split": split, "method": method, "metric": "acc", "study": acc},
            ]
    for split, methods in _TABLE3.items():
        for method, (ece, auroc) in methods.items():
            rows += [
                {"table": "Table 3", "split": split, "method": method, "metric": "ece", "study": ece},
                {"table": "Table 3", "split": split, "method": method, "metric": "auroc_cls", "study": auroc},
            ]
    for method, (u, sigma2) in _TABLE5.items():
        rows += [
            {"table": "Table 5", "split": "val", "method": method, "metric": "auroc_fail_u", "study": u},
            {
                "table": "Table 5",
                "split": "val",
                "method": method,
                "metric": "auroc_fail_sigma2",
                "study": sigma2,
            },
        ]
    for method, (val, test) in _TABLE7.items():
        rows += [
            {"table": "Table 7", "split": "val", "method": method, "metric": "fps", "study": val},
            {"table": "Table 7", "split": "test", "method": method, "metric": "fps", "study": test},
        ]
    return rows

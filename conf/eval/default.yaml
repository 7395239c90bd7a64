# Evaluation jobs (schema: uavfuse.study.driver.EvalConfig): every method, λ = 1, the study's encoding,
# θ_cls calibrated on val over {0.05, ..., 0.95} and applied unchanged on test.
methods: [ir, rgb, naive, abf, dbf, dbf_doc, gated, dms]
lambdas: [1.0]            # swept for dbf / dbf_doc only
default_lambda: 1.0
encodings: [vacuous]      # vacuous (the study) | objectness
theta_cls: auto           # auto | a number in (0, 1]
acc_variant: antiuav      # antiuav | edtc | sa

"""Artefacts on disk, read and written in one place, apart from training.

`files`: atomic writes, manifests and hashes; `runs`: a run directory's layout;
`tokenizer`, `policy`, `checkpoint`: the trained artefacts; `zoo`: the shipped models;
`loader`: `load_policy`, the one way a trained policy is loaded for use.
"""

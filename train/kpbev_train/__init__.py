"""kpbev_train: the PyTorch reference of the kpbev detector (SPEC.md), stage by stage as the
Rust core (`core/src`) computes it, plus training on Astyx HiRes2019 and export to the model
file of `docs/model-format.md`."""

__all__ = ["config", "model", "export"]

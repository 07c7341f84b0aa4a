"""Training infrastructure: the shared loop, safetensors checkpoints, and the three trainers.

    train_anchornet(data_dir, out_dir, config=AnchorNetConfig.small(), steps=..., ...)
    train_contactdm(data_dir, out_dir, config=ContactDMConfig.small(), steps=..., ...)
    train_prior(data_dir, out_dir, config=ContactDMConfig.without_contact_awareness(), ...)
    model, config, extras = load_model("runs/contactdm_small", kind="contactdm")

See docs/training.md.
"""

from genhoi_core.training.checkpoint import (has_checkpoint, load_model, load_training_state,
                                             read_checkpoint_config, save_checkpoint)
from genhoi_core.training.loop import (DistContext, TrainingError, TrainOptions, TrainResult, load_text_embeddings,
                                       seed_everything, setup_distributed)


def __getattr__(name):  # the trainers import the models: load them on first use
    if name in ("train_contactdm", "train_prior", "CONTACTDM_VARIANTS", "apply_variant"):
        from genhoi_core.training import contactdm

        return getattr(contactdm, name)
    if name == "train_anchornet":
        from genhoi_core.training import anchornet

        return anchornet.train_anchornet
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["CONTACTDM_VARIANTS", "DistContext", "TrainOptions", "TrainResult", "TrainingError", "apply_variant",
           "has_checkpoint", "load_model", "load_text_embeddings", "load_training_state", "read_checkpoint_config",
           "save_checkpoint", "seed_everything", "setup_distributed", "train_anchornet", "train_contactdm",
           "train_prior"]

"""Train and evaluate a topology-informed predictor against the naive GMM baseline.

    python train.py highlevel=vomp lowlevel=gmm
    python train.py -m highlevel=vomp,ngram,autoregressive lowlevel=gmm,mdn seed=0,1,2
"""

import hydra
from omegaconf import DictConfig

from topotorch.pipeline import register, train
from topotorch.pipeline.cli import guarded

register()


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float:
    return guarded(train, cfg)


if __name__ == "__main__":
    main()

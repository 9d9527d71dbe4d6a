"""Training: the pairs a step sees (:mod:`.data`: symmetric subsamples, augmentation, exact
targets), the training loop and its command (:mod:`.loop`: ``python -m canon.train``), and the
canonical-frame network's training and tools (:mod:`.frame`: ``python -m canon.frame``).
The configs and presets they read are :mod:`canon.config`'s."""

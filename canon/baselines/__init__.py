"""Baselines: Marin et al. 2020 (:mod:`.marin`: its losses and maps; the network is
:class:`canon.nets.marin.MarinNet`) and the axiomatic functional-map pipeline
(:mod:`.axiomatic`)."""

"""Simulated studies (``csa study``): a design of participants x tasks x conditions x
trials (:mod:`.design`), participants drawn from a population (:mod:`.population`), the
study file (:mod:`.spec`), and the runs made on a local pool or a Ray cluster and resumed
(:mod:`.engine`, :mod:`.worker`, :mod:`.runner`); a real participant's session with a
live device and NASA-TLX (:mod:`.session`, :mod:`.session_spec`). docs/study.md is the
manual."""

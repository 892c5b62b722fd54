"""Learnt models of the wiring skills, trained on self-labelled simulated data.

Kept import-light: no torch at package import, so ``import skills`` stays fast; import the
modules themselves (:mod:`skills.learning.detector`, :mod:`skills.learning.loop`, ...).
"""

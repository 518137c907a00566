"""The trained probability models that ``estimate`` reads and ``train`` writes (eqs. 5, 6, 17).

A layer below both :mod:`mvpose.estimate` and :mod:`mvpose.train`, so that neither imports the other for
them: :mod:`.matching_likelihoods`, :mod:`.selection_pdfs`, :mod:`.transition_model` and
:mod:`.trained_models` (the library file's ``models`` section).
"""

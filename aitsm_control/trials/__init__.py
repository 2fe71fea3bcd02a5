"""Trials: the paper's run matrix offline and through the nodes, bags to records, reports.

``trial`` (:mod:`.trial`) runs the matrix, ``report`` (:mod:`.report_cli`) turns bags into the
paper's tables and figures, and :mod:`.conformance` checks a driver against the contract.
"""

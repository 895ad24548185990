"""Contact-preserving shape transfer (Basset et al., MIG 2019).

Pure numpy/scipy/libigl: no web or queue code lives here.
"""
from solver.errors import InputError
from solver.options import TransferOptions, preset_options
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import TransferResult, Progress, transfer

__all__ = ["InputError", "TransferOptions", "preset_options", "TransferInputs",
           "TransferResult", "Progress", "transfer"]

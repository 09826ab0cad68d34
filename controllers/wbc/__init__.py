"""Whole-body QP on Pinocchio's dynamics; registers controller ``wbc_balance``."""

from controllers import registry
from controllers.wbc.balance import WbcBalanceController

registry.register("wbc_balance", WbcBalanceController, overwrite=True)

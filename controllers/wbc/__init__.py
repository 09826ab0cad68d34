"""Whole-body QP on Pinocchio's dynamics (controller ``wbc_balance`` in controllers.registry)."""

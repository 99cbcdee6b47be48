"""Losses: one TorchRL LossModule per algorithm, registered by the policy name."""

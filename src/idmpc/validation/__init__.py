"""Monte Carlo validation."""

from idmpc.validation.identification import IdentificationStudy, identification_study

__all__ = ["IdentificationStudy", "identification_study"]

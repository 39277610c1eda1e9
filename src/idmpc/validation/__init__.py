"""Monte Carlo validation of identification uncertainty and of designs."""

from idmpc.validation.design import DesignValidation, validate_design
from idmpc.validation.identification import IdentificationStudy, identification_study

__all__ = ["DesignValidation", "IdentificationStudy", "identification_study", "validate_design"]

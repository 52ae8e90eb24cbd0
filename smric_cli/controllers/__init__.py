"""Control laws: the numerical example's four controllers and the generic SMRIC framework."""

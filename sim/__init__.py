"""sim: jamming simulator of frictionless spherocylinders (imports only xraypack.rodtable)."""

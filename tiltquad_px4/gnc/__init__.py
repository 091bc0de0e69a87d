"""Guidance, navigation and control: LQR and cascade controllers (thesis chapter 4) and the
attitude and altitude estimators (thesis chapter 3, with the model-aided variants)."""

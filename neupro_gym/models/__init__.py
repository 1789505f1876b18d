"""Models shipped inside the package: ``default/`` is the NEUPRO model used when none is named
(``NeuproModel.load("default")``), trained by the command in the README."""

"""Inside-out and bunched classifiers and the SVMs behind them."""

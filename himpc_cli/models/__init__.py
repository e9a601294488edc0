"""Trained model artifacts: the BNN groups with the dataset columns they were fitted on."""

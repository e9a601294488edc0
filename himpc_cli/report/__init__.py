"""Tables and figures in the paper's layouts."""

"""Deep-Inspector: CSSC dataset tools, the FVGG classifier, dense sliding windows, multi-view votes."""

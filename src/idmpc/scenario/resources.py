def check_design_resources(*a, **k):
    pass

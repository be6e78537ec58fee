"""One module (or package) per pipeline stage: baseline, evaluate, leader, sensitivity,
figures, report. A stage imports the layers below it, never another stage
(tests/test_layout.py)."""

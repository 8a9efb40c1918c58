"""The studies: each module runs the many runs of one study through the workflows'
executor and writes its tables, figures and report (the reproduction, the accuracy-cost
study, the waiting-time study, the calibration of the verdict, the explorations)."""

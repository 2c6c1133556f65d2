# Evaluate checkpoint=BUNDLE or baseline=NAME on the data's test set (CONVENTIONS section 6).
name: eval

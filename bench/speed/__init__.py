"""Speed: where a frame's time goes, and what each stage costs."""

"""Battery model of Section 3.3: 1-RC equivalent circuit, fuzzy OCV models, SoC estimation."""

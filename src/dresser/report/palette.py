"""The colours of the pages' layers."""

HEAD, HAIR, BODY, GARMENT, STEP1 = "#dcc3ad", "#5b3a24", "#d9c1ad", "#3f6e9e", "#9a7fb8"
INSIDE, TUCKED = "#e0102f", "#f39c12"
SKIN_THROUGH, CLOTH_THROUGH = "#ff00c8", "#00c8ff"  # QA spots of a garment: body/garment and cloth/cloth crossings
GARMENT_THROUGH = "#ffd000"  # an outfit's garments crossing each other
OUTFIT = (GARMENT, "#4d8f5a", "#8c6d1f", "#6a4c93", "#2f4f4f", "#a0522d")  # an outfit's garments, in order
PALETTE = (HEAD, HAIR, GARMENT, STEP1, "#4d8f5a", "#8c6d1f")

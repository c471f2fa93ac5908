"""Pure metric functions (arrays in, numbers out). `METRIC_INFO` records direction and units so
that the leaderboard never hard-codes them."""

METRIC_INFO = {
    "EPE": {"higher_is_better": False, "units": "scene units (mean L2)"},
    "delta_0.05": {"higher_is_better": True, "units": "fraction of (point, time) pairs with error < 0.05"},
    "delta_0.10": {"higher_is_better": True, "units": "fraction of (point, time) pairs with error < 0.10"},
    "CD_d_1e-3": {"higher_is_better": False, "units": "1e-3 scene units^2 (0.5 x symmetric mean squared NN distance)"},
    "EMD_d": {"higher_is_better": False, "units": "scene units (mean matched distance)"},
    "PSNR": {"higher_is_better": True, "units": "dB"},
    "SSIM": {"higher_is_better": True, "units": "[0, 1]"},
    "LPIPS_alex": {"higher_is_better": False, "units": "LPIPS distance (AlexNet)"},
    "LPIPS_vgg": {"higher_is_better": False, "units": "LPIPS distance (VGG16)"},
}

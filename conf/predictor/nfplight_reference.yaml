# The authors' released TwoBranchNet (loads net_g_syn.pth / net_g_real.pth); use relation=reference.
name: nfplight_reference
variant: syn  # syn (net_g_syn.pth, 21 input channels) | real (net_g_real.pth, 33)
sizes: {width: 32, enc_blocks: [2, 2, 4, 8], middle_blocks: 12, dec_blocks: [2, 2, 2, 2]}  # the release

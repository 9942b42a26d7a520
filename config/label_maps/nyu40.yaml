# NYU Depth v2 40-class labels (Gupta et al., CVPR 2013; ScanNet's nyu40id) onto the 11 classes of
# Occ-ScanNet / the SSC benchmarks (NYUv2 SSC, SSCNet, MonoScene, ISO).
#
# Source: SSCNet (Song et al., "Semantic Scene Completion from a Single Depth Image", CVPR 2017),
# https://github.com/shurans/sscnet, matlab_code/ClassMapping.mat, the chain nyu40class -> mapNYU40to36
# (SSCNet's 36 classes) -> map36to11 (elevenClass: ceiling, floor, wall, window, chair, bed, sofa, table, tvs,
# furn, objs), written out as one table. Each comment names the NYU40 class and, in parentheses, its 36-class
# name where that differs. Id 0 (unlabelled) is unknown, not a class.
# Format: gem_occ_ros/label_map.py and docs/label_maps.md.
name: nyu40
source: "SSCNet ClassMapping.mat (nyu40class -> mapNYU40to36 -> map36to11)"
default: unknown
map:
  0: unknown          # unlabelled
  1: wall             # wall
  2: floor            # floor
  3: furniture        # cabinet (closets_wardrobes_cabinets)
  4: bed              # bed
  5: chair            # chair
  6: sofa             # sofa
  7: table            # table
  8: objects          # door
  9: window           # window
  10: furniture       # bookshelf
  11: objects         # picture (dont_care)
  12: furniture       # counter (kitchen_cabinet)
  13: window          # blinds (window)
  14: table           # desk
  15: furniture       # shelves (bookshelf)
  16: window          # curtain (window)
  17: furniture       # dresser (closets_wardrobes_cabinets)
  18: objects         # pillow
  19: objects         # mirror
  20: floor           # floor mat (floor)
  21: objects         # clothes (dont_care)
  22: ceiling         # ceiling
  23: objects         # books (dont_care)
  24: objects         # refrigerator (kitchen_appliance)
  25: tv              # television (tvs)
  26: objects         # paper (dont_care)
  27: objects         # towel (dont_care)
  28: objects         # shower curtain (shower)
  29: objects         # box (dont_care)
  30: objects         # whiteboard (dont_care)
  31: objects         # person (dont_care)
  32: furniture       # night stand
  33: furniture       # toilet
  34: objects         # sink
  35: objects         # lamp
  36: furniture       # bathtub
  37: objects         # bag (dont_care)
  38: objects         # otherstructure (dont_care)
  39: furniture       # otherfurniture (closets_wardrobes_cabinets)
  40: objects         # otherprop (household_appliance)

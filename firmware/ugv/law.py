"""The UGV's kinematic law in integer fixed point: pure, allocation-free, small ints only.

The paper's waypoint law (Harik et al., eq. cmd_law_lead), with d the distance from the
UGV's axle centre (marker R_c) to the waypoint and alpha the steering angle to it
(counter-clockwise positive, as ``ground/core/frames.py`` states for every angle):

    u   = K (d cos(alpha) - L)            forward speed
    r   = K d sin(alpha) / L              yaw rate (counter-clockwise positive)
    v_R = u + r W / 2,   v_L = u - r W / 2   wheel speeds, W = track width

then the saturation: when the faster wheel exceeds the wheel speed limit vmax, both
wheels are scaled by the same factor, so the commanded curvature r / u is kept.

Everything here is in the protocol's wire units (no SI): d in mm (0..65535), alpha in
1e-4 rad (-31416..31416), K in 1e-4 1/s (``k_e4``), L and W in mm, speeds in mm/s.
``float_reference`` is the same law in floating point (SI units); the fixed-point path
is tested against it (within 1 mm/s over the whole input range, tests/firmware).

Why it looks like this (MicroPython constraints, checked by the tests):
  * every intermediate value stays below 2**30 in magnitude, since small ints are 31-bit
    on the RP2040 and a bigger result would silently become a heap-allocated big int;
  * a function whose locals plus stack exceed ~11 words gets its frame from the heap on
    every call, so the work is split into short functions with few locals;
  * sine and cosine come from one quarter-wave table (Q20, 1024 intervals, linear
    interpolation, error < 4e-7).  Angles are mapped to table units with pi ~= 355/113 (relative error
    8.5e-8), so the quadrant folds are exact integer operations.

Public API
  ``Law(k_e4, l_mm, track_mm, vmax_mm_s)``: ``.compute(d_mm, alpha_e4)`` sets
  ``.left`` and ``.right`` (int mm/s) without allocating; ``.configure(...)`` changes
  the parameters (values assumed range-checked by ``config.check``).
  ``wheel_speeds(d_mm, alpha_e4, k_e4=1000, l_mm=150, track_mm=200, vmax_mm_s=500)``
  returns ``(left_mm_s, right_mm_s)`` (convenience for host code; allocates a tuple).
  ``Slew()``: ``.update(left, right, step_mm_s)`` limits the change of both wheel speeds.
  ``sin_q20(alpha_e4)``: sine of an angle in 1e-4 rad, scaled by 2**20.
  ``float_reference(d_m, alpha_rad, k, l_m, track_m, vmax_m_s)`` -> (v_l, v_r) m/s.
"""

try:
    from micropython import const
except ImportError:
    from protocol.compat import const

# Angle units inside this module: 1e-4 rad times 113, so that pi/2 = 5000 * 355 = 1775000
# exactly (pi ~= 355/113).
_QUARTER = const(1775000)
_HALF = const(3550000)
_FULL = const(7100000)
_STEP8 = const(221875)  # _QUARTER / 8: one table interval is _STEP8 / 128
_ROUND8 = const(110937)  # _STEP8 // 2, for rounding the interpolation
_F = const(8)  # internal fraction bits of mm and mm/s values
_HALF_LSB = const(128)  # 2**(_F-1)
_NORM = const(65536)  # saturation normalises magnitudes below this (precision 2**-15)

# round(2**20 * sin(i * (pi/2) / 1024)) for i = 0..1024 (checked by tests/firmware).
_T = (
    0, 1608, 3217, 4825, 6434, 8042, 9651, 11259, 12868, 14476, 16084, 17693,
    19301, 20909, 22517, 24125, 25733, 27341, 28949, 30557, 32165, 33773, 35380, 36988,
    38595, 40203, 41810, 43417, 45024, 46631, 48238, 49845, 51451, 53058, 54664, 56270,
    57876, 59482, 61088, 62694, 64299, 65905, 67510, 69115, 70720, 72325, 73929, 75534,
    77138, 78742, 80346, 81950, 83553, 85156, 86759, 88362, 89965, 91567, 93170, 94772,
    96374, 97975, 99576, 101178, 102778, 104379, 105979, 107580, 109179, 110779, 112378, 113978,
    115576, 117175, 118773, 120371, 121969, 123566, 125163, 126760, 128357, 129953, 131549, 133145,
    134740, 136335, 137930, 139524, 141118, 142712, 144305, 145898, 147491, 149083, 150675, 152267,
    153858, 155449, 157039, 158630, 160219, 161809, 163398, 164987, 166575, 168163, 169750, 171337,
    172924, 174510, 176096, 177682, 179267, 180851, 182435, 184019, 185602, 187185, 188768, 190350,
    191931, 193512, 195093, 196673, 198253, 199832, 201411, 202989, 204567, 206144, 207721, 209298,
    210873, 212449, 214024, 215598, 217172, 218745, 220318, 221891, 223462, 225034, 226604, 228175,
    229744, 231313, 232882, 234450, 236018, 237585, 239151, 240717, 242282, 243847, 245411, 246974,
    248537, 250100, 251661, 253223, 254783, 256343, 257903, 259461, 261020, 262577, 264134, 265690,
    267246, 268801, 270356, 271909, 273462, 275015, 276567, 278118, 279669, 281218, 282768, 284316,
    285864, 287411, 288958, 290504, 292049, 293594, 295137, 296680, 298223, 299765, 301306, 302846,
    304386, 305924, 307463, 309000, 310537, 312073, 313608, 315142, 316676, 318209, 319741, 321273,
    322804, 324334, 325863, 327391, 328919, 330446, 331972, 333498, 335022, 336546, 338069, 339591,
    341113, 342633, 344153, 345672, 347190, 348707, 350224, 351740, 353255, 354769, 356282, 357794,
    359306, 360816, 362326, 363835, 365343, 366851, 368357, 369863, 371367, 372871, 374374, 375876,
    377377, 378878, 380377, 381875, 383373, 384870, 386365, 387860, 389354, 390847, 392339, 393831,
    395321, 396810, 398299, 399786, 401273, 402758, 404243, 405727, 407209, 408691, 410172, 411652,
    413131, 414609, 416085, 417561, 419036, 420510, 421983, 423455, 424926, 426396, 427865, 429333,
    430800, 432266, 433731, 435195, 436658, 438120, 439581, 441041, 442499, 443957, 445414, 446869,
    448324, 449778, 451230, 452681, 454132, 455581, 457029, 458476, 459922, 461367, 462811, 464254,
    465696, 467136, 468576, 470014, 471452, 472888, 474323, 475757, 477190, 478621, 480052, 481482,
    482910, 484337, 485763, 487188, 488612, 490034, 491456, 492876, 494295, 495713, 497130, 498546,
    499960, 501374, 502786, 504197, 505606, 507015, 508422, 509828, 511233, 512637, 514040, 515441,
    516841, 518240, 519638, 521034, 522430, 523824, 525216, 526608, 527998, 529387, 530775, 532162,
    533547, 534931, 536314, 537696, 539076, 540455, 541833, 543209, 544584, 545958, 547331, 548702,
    550072, 551441, 552808, 554175, 555539, 556903, 558265, 559626, 560986, 562344, 563701, 565057,
    566411, 567764, 569115, 570466, 571815, 573162, 574509, 575853, 577197, 578539, 579880, 581220,
    582558, 583894, 585230, 586564, 587896, 589227, 590557, 591886, 593213, 594538, 595863, 597186,
    598507, 599827, 601146, 602463, 603779, 605093, 606406, 607717, 609028, 610336, 611643, 612949,
    614254, 615556, 616858, 618158, 619456, 620754, 622049, 623343, 624636, 625927, 627217, 628505,
    629792, 631077, 632361, 633643, 634924, 636204, 637482, 638758, 640033, 641306, 642578, 643848,
    645117, 646384, 647650, 648914, 650177, 651438, 652698, 653956, 655213, 656468, 657721, 658973,
    660224, 661472, 662720, 663965, 665210, 666452, 667693, 668933, 670171, 671407, 672642, 673875,
    675106, 676336, 677565, 678791, 680017, 681240, 682462, 683683, 684901, 686119, 687334, 688548,
    689760, 690971, 692180, 693387, 694593, 695797, 697000, 698201, 699400, 700598, 701794, 702988,
    704181, 705372, 706561, 707749, 708935, 710119, 711302, 712483, 713662, 714840, 716015, 717190,
    718362, 719533, 720702, 721870, 723036, 724200, 725362, 726523, 727682, 728839, 729995, 731148,
    732301, 733451, 734600, 735747, 736892, 738035, 739177, 740317, 741455, 742592, 743726, 744859,
    745991, 747120, 748248, 749374, 750498, 751621, 752741, 753860, 754977, 756093, 757206, 758318,
    759428, 760536, 761643, 762747, 763850, 764951, 766051, 767148, 768244, 769338, 770430, 771520,
    772608, 773695, 774780, 775862, 776944, 778023, 779100, 780176, 781250, 782322, 783392, 784460,
    785526, 786591, 787654, 788715, 789774, 790831, 791886, 792939, 793991, 795041, 796089, 797134,
    798179, 799221, 800261, 801299, 802336, 803371, 804403, 805434, 806463, 807490, 808516, 809539,
    810560, 811580, 812597, 813613, 814627, 815638, 816648, 817656, 818662, 819666, 820669, 821669,
    822667, 823664, 824658, 825651, 826641, 827630, 828616, 829601, 830584, 831565, 832544, 833521,
    834495, 835468, 836439, 837409, 838376, 839341, 840304, 841265, 842224, 843181, 844137, 845090,
    846041, 846990, 847937, 848883, 849826, 850767, 851706, 852644, 853579, 854512, 855443, 856373,
    857300, 858225, 859148, 860069, 860988, 861905, 862821, 863734, 864645, 865554, 866460, 867365,
    868268, 869169, 870068, 870964, 871859, 872752, 873642, 874531, 875417, 876302, 877184, 878064,
    878942, 879818, 880692, 881564, 882434, 883302, 884168, 885032, 885893, 886753, 887610, 888465,
    889319, 890170, 891019, 891866, 892711, 893553, 894394, 895233, 896069, 896903, 897736, 898566,
    899394, 900220, 901043, 901865, 902684, 903502, 904317, 905130, 905941, 906750, 907557, 908361,
    909164, 909964, 910762, 911558, 912352, 913144, 913934, 914721, 915506, 916290, 917071, 917849,
    918626, 919401, 920173, 920943, 921711, 922477, 923241, 924002, 924761, 925519, 926274, 927026,
    927777, 928525, 929272, 930016, 930758, 931497, 932235, 932970, 933703, 934434, 935163, 935889,
    936614, 937336, 938056, 938773, 939489, 940202, 940913, 941622, 942328, 943033, 943735, 944435,
    945133, 945828, 946522, 947213, 947901, 948588, 949272, 949955, 950634, 951312, 951988, 952661,
    953332, 954000, 954667, 955331, 955993, 956653, 957310, 957965, 958618, 959269, 959918, 960564,
    961208, 961849, 962489, 963126, 963761, 964393, 965024, 965652, 966278, 966901, 967522, 968141,
    968758, 969372, 969984, 970594, 971202, 971807, 972410, 973011, 973609, 974205, 974799, 975391,
    975980, 976567, 977151, 977734, 978314, 978892, 979467, 980040, 980611, 981180, 981746, 982310,
    982871, 983430, 983987, 984542, 985094, 985644, 986192, 986737, 987281, 987821, 988360, 988896,
    989429, 989961, 990490, 991017, 991541, 992063, 992583, 993100, 993616, 994128, 994639, 995147,
    995652, 996156, 996657, 997156, 997652, 998146, 998638, 999127, 999614, 1000098, 1000581, 1001061,
    1001538, 1002013, 1002486, 1002957, 1003425, 1003890, 1004354, 1004815, 1005273, 1005730, 1006184, 1006635,
    1007084, 1007531, 1007976, 1008418, 1008857, 1009295, 1009730, 1010162, 1010592, 1011020, 1011446, 1011869,
    1012289, 1012708, 1013124, 1013537, 1013948, 1014357, 1014763, 1015167, 1015569, 1015968, 1016365, 1016759,
    1017151, 1017541, 1017928, 1018313, 1018696, 1019076, 1019453, 1019829, 1020201, 1020572, 1020940, 1021306,
    1021669, 1022030, 1022388, 1022744, 1023098, 1023449, 1023798, 1024144, 1024488, 1024830, 1025169, 1025506,
    1025840, 1026172, 1026502, 1026829, 1027153, 1027476, 1027795, 1028113, 1028428, 1028740, 1029051, 1029358,
    1029664, 1029967, 1030267, 1030565, 1030861, 1031154, 1031445, 1031733, 1032019, 1032303, 1032584, 1032862,
    1033138, 1033412, 1033684, 1033953, 1034219, 1034483, 1034745, 1035004, 1035261, 1035515, 1035767, 1036016,
    1036263, 1036508, 1036750, 1036990, 1037227, 1037462, 1037694, 1037924, 1038151, 1038376, 1038599, 1038819,
    1039037, 1039252, 1039465, 1039675, 1039883, 1040089, 1040292, 1040492, 1040690, 1040886, 1041079, 1041270,
    1041458, 1041644, 1041828, 1042008, 1042187, 1042363, 1042537, 1042708, 1042877, 1043043, 1043207, 1043368,
    1043527, 1043683, 1043837, 1043989, 1044138, 1044284, 1044429, 1044570, 1044709, 1044846, 1044981, 1045112,
    1045242, 1045369, 1045493, 1045615, 1045735, 1045852, 1045967, 1046079, 1046188, 1046296, 1046401, 1046503,
    1046603, 1046700, 1046795, 1046888, 1046978, 1047065, 1047150, 1047233, 1047313, 1047391, 1047466, 1047539,
    1047609, 1047677, 1047742, 1047805, 1047865, 1047923, 1047979, 1048032, 1048083, 1048131, 1048176, 1048219,
    1048260, 1048298, 1048334, 1048368, 1048398, 1048427, 1048453, 1048476, 1048497, 1048516, 1048532, 1048545,
    1048556, 1048565, 1048571, 1048575, 1048576,
)


def _sin(x):
    """sin of x (units: pi/2 = 1775000, |x| < 2 * 7100000) in Q20 (1.0 = 2**20)."""
    n = 0
    if x < 0:
        x = -x
        n = 1
    if x >= _FULL:
        x -= _FULL
    if x >= _FULL:
        x -= _FULL
    if x >= _HALF:
        x -= _HALF
        n ^= 1
    if x > _QUARTER:
        x = _HALF - x
    x <<= 7  # table index = x * 1024 / _QUARTER = x * 128 / _STEP8; <= 2.3e8
    i = x // _STEP8
    x -= i * _STEP8  # position inside the interval, 0.._STEP8-1
    s = _T[i]
    if x:
        s += ((_T[i + 1] - s) * x + _ROUND8) // _STEP8  # |dT| <= 1609: <= 3.6e8
    return -s if n else s


def sin_q20(alpha_e4):
    """sin(alpha) scaled by 2**20, alpha in 1e-4 rad (|alpha_e4| <= 62832)."""
    return _sin(alpha_e4 * 113)


def _dmul(d, c):
    """d (mm, 0..65535) times c (Q20, |c| <= 2**20) in mm with _F fraction bits.

    d * c can reach 2**36, so d is split at 2**8 to keep each product below 2**28.
    """
    return (((d >> 8) * c) >> 4) + (((d & 255) * c) >> 12)


def _kmul(x, k):
    """x * k / 10000 for |x| < 2**25 and k <= 10000 without exceeding 2**30."""
    q = x // 10000
    return k * q + (k * (x - q * 10000)) // 10000


def _ratio(x, w, l2):
    """x * w / l2 for |x| < 2**25, w <= 1000 and 40 <= l2 <= 4000 (below 2**30)."""
    q = x // l2
    return w * q + (w * (x - q * l2)) // l2


def _scale(v, s, m):
    """round(v * s / m) for |v| <= m < _NORM and s <= 5000 (products below 2**30)."""
    return (2 * v * s + m) // (2 * m)


def _shift_for(m):
    """Number of right shifts that bring m (> 0, < 2**30) below _NORM."""
    n = 0
    while m >= _NORM:
        m >>= 1
        n += 1
    return n


class Law:
    """The saturated law with fixed parameters; ``compute`` allocates nothing."""

    def __init__(self, k_e4=1000, l_mm=150, track_mm=200, vmax_mm_s=500):
        self.left = 0
        self.right = 0
        self.saturated = False  # the last compute() scaled both wheels down
        self.configure(k_e4, l_mm, track_mm, vmax_mm_s)

    def configure(self, k_e4, l_mm, track_mm, vmax_mm_s):
        """K in 1e-4 1/s (1..10000), L in mm (20..2000), W in mm (50..1000),
        wheel speed limit in mm/s (1..5000); ranges enforced by ``config.check``."""
        self.k = k_e4
        self.l_f = l_mm << _F
        self.l2 = 2 * l_mm
        self.w = track_mm
        self.vmax = vmax_mm_s
        self.vmax_f = vmax_mm_s << _F

    def compute(self, d_mm, alpha_e4):
        """Wheel speeds for one setpoint; results in ``.left`` / ``.right`` (mm/s)."""
        x = alpha_e4 * 113
        # u and r W / 2 in mm/s with _F fraction bits
        u = _kmul(_dmul(d_mm, _sin(x + _QUARTER)) - self.l_f, self.k)
        x = _ratio(_kmul(_dmul(d_mm, _sin(x)), self.k), self.w, self.l2)
        self._saturate(u - x, u + x)

    def _saturate(self, vl, vr):
        m = vl if vl >= 0 else -vl
        if vr > m:
            m = vr
        elif -vr > m:
            m = -vr
        if m <= self.vmax_f:
            self.saturated = False
            self.left = (vl + _HALF_LSB) >> _F
            self.right = (vr + _HALF_LSB) >> _F
            return
        # Same factor for both wheels keeps the curvature; normalise first so the
        # products of the final division stay small.
        self.saturated = True
        sh = _shift_for(m)
        if sh:
            r = 1 << (sh - 1)  # round to nearest, not floor, on the way down
            m = (m + r) >> sh
            vl = (vl + r) >> sh
            vr = (vr + r) >> sh
        self.left = _scale(vl, self.vmax, m)
        self.right = _scale(vr, self.vmax, m)


def wheel_speeds(d_mm, alpha_e4, k_e4=1000, l_mm=150, track_mm=200, vmax_mm_s=500):
    """``(left_mm_s, right_mm_s)`` for one setpoint (host convenience; allocates)."""
    law = Law(k_e4, l_mm, track_mm, vmax_mm_s)
    law.compute(d_mm, alpha_e4)
    return law.left, law.right


def _shrink(dv, step, m):
    """dv * step / m rounded towards zero, |dv| <= m, step < m (m < _NORM)."""
    if dv >= 0:
        return (dv * step) // m
    return -((-dv * step) // m)


class Slew:
    """Wheel acceleration limit that keeps the curvature of the change.

    ``update(left, right, step)`` moves ``.left`` / ``.right`` (mm/s) towards the
    targets by at most ``step`` mm/s on the wheel that changes most, the other wheel by
    the same fraction; ``step <= 0`` means no limit.  Allocation-free.
    """

    def __init__(self):
        self.left = 0
        self.right = 0

    def reset(self):
        self.left = 0
        self.right = 0

    def update(self, left, right, step):
        # few locals on purpose: a bigger frame would come from the heap on every call
        m = _mag2(left - self.left, right - self.right)
        if step <= 0 or m <= step:
            self.left = left
            self.right = right
            return
        self.left += _shrink(left - self.left, step, m)
        self.right += _shrink(right - self.right, step, m)


def _mag2(a, b):
    """max(|a|, |b|)."""
    if a < 0:
        a = -a
    if b < 0:
        b = -b
    return a if a >= b else b


def float_reference(d_m, alpha_rad, k, l_m, track_m, vmax_m_s):
    """The same saturated law in floating point, SI units: returns (v_l, v_r) in m/s.

    The specification the fixed-point ``Law`` is tested against (host only: floats
    allocate on MicroPython).
    """
    import math

    u = k * (d_m * math.cos(alpha_rad) - l_m)
    half = k * d_m * math.sin(alpha_rad) / l_m * track_m / 2
    vl = u - half
    vr = u + half
    m = max(abs(vl), abs(vr))
    if m > vmax_m_s:
        vl *= vmax_m_s / m
        vr *= vmax_m_s / m
    return vl, vr

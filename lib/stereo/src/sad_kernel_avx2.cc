// The SAD row kernel compiled for avx2 (flags set in lib/stereo/CMakeLists.txt).
#define SAD_KERNEL_NAME sad_band_avx2
#include "sad_kernel_impl.h"

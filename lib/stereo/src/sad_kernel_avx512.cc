// The SAD row kernel compiled for avx512 (flags set in lib/stereo/CMakeLists.txt).
#define SAD_KERNEL_NAME sad_band_avx512
#include "sad_kernel_impl.h"

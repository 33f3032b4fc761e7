// The SAD row kernel compiled for generic (flags set in lib/stereo/CMakeLists.txt).
#define SAD_KERNEL_NAME sad_band_generic
#include "sad_kernel_impl.h"

/* presets.c - colour data of the built-in presets (ParaView's RGBPoints). */
#include "presets.h"

static const double COOL_TO_WARM[] = {
    0.0, 0.23137254902, 0.298039215686, 0.752941176471,
    0.5, 0.865,         0.865,          0.865,
    1.0, 0.705882352941, 0.0156862745098, 0.149019607843,
};
static const double GRAYSCALE[] = { 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0 };

const cvr_preset_t cvr_presets[] = {
    { "Cool to Warm", 1, 3, COOL_TO_WARM },
    { "Grayscale", 0, 2, GRAYSCALE },
};
const int cvr_npresets = (int)(sizeof cvr_presets / sizeof cvr_presets[0]);

/* presets.h - the built-in ParaView colour presets (data in presets.c).
 * Callers: tf.c (a preset named in a transfer function) and api.c
 * (GET /v1/presets, the page's colour bars). */
#ifndef CVR_PRESETS_H
#define CVR_PRESETS_H

/* Colour interpolation spaces (ParaView ColorSpace). */
enum { CVR_CS_RGB = 0, CVR_CS_DIVERGING = 1, CVR_CS_LAB = 2 };

typedef struct cvr_preset {
    const char   *name;
    int           space;       /* CVR_CS_* */
    int           npoints;     /* RGBPoints: s r g b per point */
    const double *rgb;
} cvr_preset_t;

extern const cvr_preset_t cvr_presets[];
extern const int cvr_npresets;

#endif

/* presets.h - the built-in ParaView colour presets (data in presets.c). */
#ifndef CVR_PRESETS_H
#define CVR_PRESETS_H

typedef struct cvr_preset {
    const char   *name;
    int           diverging;   /* ParaView ColorSpace "Diverging" (Msh interpolation) */
    int           npoints;     /* RGBPoints: s r g b per point */
    const double *rgb;
} cvr_preset_t;

extern const cvr_preset_t cvr_presets[];
extern const int cvr_npresets;

#endif

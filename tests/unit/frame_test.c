/* frame_test.c - flux, occupancy and walls frames: scaling, downsampling, cropping, limits. */
#include "frame.h"
#include "tcase.h"
#include "world.h"

#include <stdlib.h>

static sim_t *spike_world(void)
{
    params_t p = params_default();
    sim_t *s = world_box(64, &p, 1);
    stim_t a = sim_stim_attract(s, shape_point(10, 10));
    a.value = 51; /* 3x3 cells of 51 after one projection */
    sim_stim_add(s, &a, 0, NULL, NULL);
    sim_stage_project(s);
    return s;
}

static void test_auto_and_fixed_scale(void)
{
    sim_t *s = spike_world();
    sim_view v = sim_get_view(s);
    uint8_t px[64 * 64];
    frame_info fi;
    frame_spec fs = frame_default_spec();
    CHECK(frame_render(&v, &fs, px, sizeof px, &fi, NULL) == PH_OK);
    CHECK(fi.out_w == 64 && fi.out_h == 64 && fi.scale == 51);
    CHECK(px[10 * 64 + 10] == 255 && px[9 * 64 + 9] == 255 && px[0] == 0 && px[12 * 64 + 12] == 0);
    fs.auto_scale = false;
    fs.scale = 102;
    CHECK(frame_render(&v, &fs, px, sizeof px, &fi, NULL) == PH_OK);
    CHECK(fi.scale == 102 && px[10 * 64 + 10] == 128);
    fs.scale = 10; /* saturates */
    frame_render(&v, &fs, px, sizeof px, &fi, NULL);
    CHECK(px[10 * 64 + 10] == 255);
    sim_destroy(s);
}

static void test_downsample_and_crop(void)
{
    sim_t *s = spike_world();
    sim_view v = sim_get_view(s);
    uint8_t px[64 * 64];
    frame_info fi;
    frame_spec fs = frame_default_spec();
    fs.downsample = 3;
    CHECK(frame_render(&v, &fs, px, sizeof px, &fi, NULL) == PH_OK);
    CHECK(fi.out_w == 22 && fi.out_h == 22); /* 64 / 3 rounded up: partial last block */
    CHECK(px[3 * 22 + 3] == 255);            /* the block (9..11, 9..11) holds the spike */
    fs = frame_default_spec();
    fs.x0 = 8, fs.y0 = 8, fs.w = 5, fs.h = 4;
    CHECK(frame_render(&v, &fs, px, sizeof px, &fi, NULL) == PH_OK);
    CHECK(fi.out_w == 5 && fi.out_h == 4 && px[1 * 5 + 1] == 255 && px[0] == 0);
    sim_destroy(s);
}

static void test_occupancy_frame(void)
{
    params_t p = params_default();
    sim_t *s = world_box(16, &p, 1);
    sim_put_particle(s, 0, 0, 0, NULL);
    sim_put_particle(s, 1, 0, 0, NULL);
    sim_view v = sim_get_view(s);
    uint8_t px[256];
    frame_info fi;
    frame_spec fs = frame_default_spec();
    fs.kind = FRAME_OCCUPANCY;
    fs.downsample = 2;
    CHECK(frame_render(&v, &fs, px, sizeof px, &fi, NULL) == PH_OK);
    CHECK(px[0] == 128 && px[1] == 0); /* 2 of 4 cells occupied */
    sim_destroy(s);
}

/* Walls frames: the wall fraction of each block, whatever the particles and the trail. */
static void test_walls_frame(void)
{
    params_t p = params_default();
    sim_t *s = world_box(16, &p, 1);
    shape_t r = shape_rect(0, 0, 3, 16);
    uint32_t removed;
    CHECK(sim_set_walls(s, &r, true, &removed, NULL) == PH_OK);
    sim_put_particle(s, 8, 8, 0, NULL);
    sim_view v = sim_get_view(s);
    uint8_t px[256];
    frame_info fi;
    frame_spec fs = frame_default_spec();
    fs.kind = FRAME_WALLS;
    fs.downsample = 2;
    CHECK(frame_render(&v, &fs, px, sizeof px, &fi, NULL) == PH_OK);
    CHECK(fi.out_w == 8 && fi.scale == 1.0);
    /* columns 0-1 walls, 2 wall and 3 free, then free (the particle is not a wall) */
    CHECK(px[0] == 255 && px[1] == 128 && px[2] == 0 && px[4 * 8 + 4] == 0);
    sim_destroy(s);
}

static void test_rejections(void)
{
    sim_t *s = spike_world();
    sim_view v = sim_get_view(s);
    uint8_t px[16];
    frame_info fi;
    ph_msg msg;
    frame_spec fs = frame_default_spec();
    CHECK(frame_render(&v, &fs, px, sizeof px, &fi, &msg) == PH_ELIMIT);
    fs.x0 = 60, fs.w = 10, fs.h = 1;
    CHECK(frame_size(&v, &fs, &fi, &msg) == PH_ERANGE && strstr(msg.text, "crop"));
    fs = frame_default_spec();
    fs.downsample = 0;
    CHECK(frame_size(&v, &fs, &fi, &msg) == PH_ERANGE && strstr(msg.text, "downsample"));
    fs = frame_default_spec();
    fs.auto_scale = false;
    fs.scale = NAN;
    CHECK(frame_size(&v, &fs, &fi, &msg) == PH_ERANGE && strstr(msg.text, "scale"));
    sim_destroy(s);
}

static const tcase cases[] = {
    {"auto_and_fixed_scale", test_auto_and_fixed_scale},
    {"downsample_and_crop", test_downsample_and_crop},
    {"occupancy_frame", test_occupancy_frame},
    {"walls_frame", test_walls_frame},
    {"rejections", test_rejections},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}

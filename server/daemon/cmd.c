/* cmd.c - the command table and its handlers. Each handler validates every field
 * before it changes anything, so a refused command leaves the state as it was. */
#include "cmd.h"

#include "file.h"
#include "frame.h"
#include "log.h"
#include "persist.h"
#include "proto.h"
#include "srv.h"
#include "tele.h"

#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    physd *d;
    const msgpack_object *req;
    proto_reply *r;
    proto_error *e;
    const char *client;
    cmd_origin origin;
    uint64_t steps; /* set by step: the reply waits for this many steps */
    bool barrier;   /* set by barrier_step: the steps are the barrier's */
    char *batch;    /* ... and its commands, packed (NULL: none) */
    size_t batch_len;
} call;

typedef ph_err (*handler)(call *c);

typedef struct {
    const char *name;
    handler fn;
    bool mutates; /* applied commands are logged on the events channel */
    cmd_field fields[CMD_MAX_FIELDS];
} command;

#define COORD 1e6 /* coordinates are validated against the lattice by the core */
#define REJECT_EVENTS_PER_S 20 /* rejections published one by one; the rest are counted */

/* csim: the model the call acts on. */
static sim_t *csim(const call *c)
{
    return world_sim(c->d->world);
}

/* ---- shared field readers ------------------------------------------------------------ */

static ph_err get_shape(call *c, const char *default_kind, shape_t *s)
{
    char kind[16];
    strcpy(kind, default_kind);
    ph_err err = proto_get_str(c->req, "shape", false, kind, sizeof kind, c->e);
    if (err)
        return err;
    memset(s, 0, sizeof *s);
    if (!strcmp(kind, "polygon")) {
        const msgpack_object *pts = proto_field(c->req, "points");
        if (!pts)
            return proto_fail(c->e, PH_EMISSING, "points",
                              "a polygon needs \"points\": [[x, y], ...]");
        if (pts->type != MSGPACK_OBJECT_ARRAY)
            return proto_fail(c->e, PH_ETYPE, "points", "\"points\" must be [[x, y], ...]");
        if (pts->via.array.size < 3 || pts->via.array.size > SHAPE_MAX_VERTICES)
            return proto_fail(c->e, PH_ERANGE, "points", "a polygon needs 3 to %d points",
                              SHAPE_MAX_VERTICES);
        s->kind = SHAPE_POLYGON;
        s->nverts = (int)pts->via.array.size;
        for (int i = 0; i < s->nverts; i++) {
            const msgpack_object *p = &pts->via.array.ptr[i];
            if (p->type != MSGPACK_OBJECT_ARRAY || p->via.array.size != 2 ||
                !proto_obj_num(&p->via.array.ptr[0], &s->vx[i]) ||
                !proto_obj_num(&p->via.array.ptr[1], &s->vy[i]))
                return proto_fail(c->e, PH_ETYPE, "points", "point %d must be [x, y] numbers", i);
        }
        s->x = s->vx[0], s->y = s->vy[0];
        return PH_OK;
    }
    if ((err = proto_get_num(c->req, "x", true, -COORD, COORD, &s->x, c->e)) ||
        (err = proto_get_num(c->req, "y", true, -COORD, COORD, &s->y, c->e)))
        return err;
    if (!strcmp(kind, "point")) {
        s->kind = SHAPE_POINT;
    } else if (!strcmp(kind, "disc")) {
        s->kind = SHAPE_DISC;
        err = proto_get_num(c->req, "r", true, 0, COORD, &s->r, c->e);
    } else if (!strcmp(kind, "rect")) {
        s->kind = SHAPE_RECT;
        if (!(err = proto_get_num(c->req, "w", true, 0, COORD, &s->w, c->e)))
            err = proto_get_num(c->req, "h", true, 0, COORD, &s->h, c->e);
    } else {
        return proto_fail(c->e, PH_EINVAL, "shape",
                          "shape must be \"point\", \"disc\", \"rect\" or \"polygon\", got \"%s\"",
                          kind);
    }
    return err;
}

/* shape_field names the request field a refused shape is at fault in, as shape_validate
 * judges it: a size, the points, or the position; an attractant's radius is the field
 * "radius" where the request says so. moved: the shape went where a request's x and y
 * (move) put it, which are then at fault for its vertices too. A shape the core found
 * no fault in is at fault in its position (off_lattice). */
static const char *shape_field(const call *c, const shape_t *s, bool moved)
{
    sim_view v = sim_get_view(csim(c));
    switch (shape_fault_of(s, v.w, v.h)) {
    case SHAPE_FAULT_KIND:
        return "shape";
    case SHAPE_FAULT_VERTICES:
        return "points";
    case SHAPE_FAULT_VERTEX_X:
        return moved ? "x" : "points";
    case SHAPE_FAULT_VERTEX_Y:
        return moved ? "y" : "points";
    case SHAPE_FAULT_W:
        return "w";
    case SHAPE_FAULT_H:
        return "h";
    case SHAPE_FAULT_R:
        return proto_field(c->req, "radius") ? "radius" : "r";
    case SHAPE_FAULT_X:
        return "x";
    case SHAPE_FAULT_Y:
        return "y";
    case SHAPE_FAULT_NONE:
        break;
    }
    if (s->kind == SHAPE_POLYGON && !moved)
        return "points";
    return fabs(s->x) > fabs(s->y) ? "x" : "y";
}

/* off_lattice refuses an attractant with no cell on the lattice: it would do nothing.
 * (Lights may lie partly or wholly outside: PROTOCOL.md "Coordinates and shapes".) */
static ph_err off_lattice(call *c, const stim_t *st, bool moved)
{
    sim_view v = sim_get_view(csim(c));
    int x0, y0, x1, y1;
    if (st->kind != STIM_ATTRACT || shape_bounds(&st->shape, v.w, v.h, &x0, &y0, &x1, &y1))
        return PH_OK;
    return proto_fail(c->e, PH_ERANGE, shape_field(c, &st->shape, moved),
                      "an attractant at (%g, %g) covers no cell of the %dx%d lattice", st->shape.x,
                      st->shape.y, v.w, v.h);
}

/* core_error turns a core failure into a reply error; field names the request field. */
static ph_err core_error(call *c, ph_err code, const char *field, const ph_msg *m)
{
    return proto_fail(c->e, code, field, "%s", m->text);
}

/* shape_refused refuses a shape the core would refuse, as it would, but before any work
 * over the cells it covers (its area, its cells' walls): a refusal costs no more than
 * reading the request. */
static ph_err shape_refused(call *c, const shape_t *s, bool moved)
{
    sim_view v = sim_get_view(csim(c));
    ph_msg m;
    ph_err err = shape_validate(s, v.w, v.h, &m);
    return err ? core_error(c, err, shape_field(c, s, moved), &m) : PH_OK;
}

static uint32_t get_stim_id(call *c, ph_err *err)
{
    int64_t id = 0;
    *err = proto_get_int(c->req, "stimulus", true, 1, UINT32_MAX, &id, c->e);
    return (uint32_t)id;
}

/* ---- packing ------------------------------------------------------------------------- */

static void pack_kv_num(msgpack_packer *pk, const char *k, double v)
{
    proto_pack_str(pk, k);
    msgpack_pack_double(pk, v);
}

static void pack_kv_int(msgpack_packer *pk, const char *k, int64_t v)
{
    proto_pack_str(pk, k);
    msgpack_pack_int64(pk, v);
}

static void pack_blob(msgpack_packer *pk, const blob_desc *b)
{
    msgpack_pack_map(pk, 21);
    pack_kv_int(pk, "id", b->id);
    pack_kv_int(pk, "parent", b->parent);
    pack_kv_int(pk, "count", b->count);
    pack_kv_int(pk, "area", b->area);
    pack_kv_num(pk, "cx", b->cx);
    pack_kv_num(pk, "cy", b->cy);
    pack_kv_int(pk, "x0", b->x0);
    pack_kv_int(pk, "y0", b->y0);
    pack_kv_int(pk, "x1", b->x1);
    pack_kv_int(pk, "y1", b->y1);
    pack_kv_num(pk, "orientation", b->orientation);
    pack_kv_num(pk, "eccentricity", b->eccentricity);
    pack_kv_num(pk, "major", b->major);
    pack_kv_num(pk, "minor", b->minor);
    pack_kv_num(pk, "circularity", b->circularity);
    pack_kv_num(pk, "mean_flux", b->mean_flux);
    pack_kv_num(pk, "vx", b->vx);
    pack_kv_num(pk, "vy", b->vy);
    pack_kv_int(pk, "born", (int64_t)b->born);
    pack_kv_int(pk, "lineage_step", (int64_t)b->lineage_step);
    proto_pack_str(pk, "absorbed");
    msgpack_pack_array(pk, b->nabsorbed);
    for (uint32_t i = 0; i < b->nabsorbed; i++)
        msgpack_pack_uint32(pk, b->absorbed[i]);
}

static void pack_blobs(const physd *d, proto_reply *r)
{
    const blob_tracker *t = world_blobs(d->world);
    proto_key(r, "blobs");
    msgpack_pack_array(&r->pk, blob_count(t));
    for (uint32_t i = 0; i < blob_count(t); i++)
        pack_blob(&r->pk, blob_at(t, i));
    proto_kv_int(r, "strays", blob_strays(t));
    proto_kv_int(r, "blobs_step", (int64_t)blob_step(t));
}

static void pack_stimulus(msgpack_packer *pk, const stim_t *s)
{
    bool light = s->kind == STIM_LIGHT;
    msgpack_pack_map(pk, light ? 9 : 12);
    pack_kv_int(pk, "stimulus", s->id);
    proto_pack_str(pk, "kind");
    proto_pack_str(pk, light ? "light" : "attract");
    proto_pack_str(pk, "shape");
    proto_pack_str(pk, shape_kind_name(s->shape.kind));
    proto_pack_str(pk, "geometry");
    if (s->shape.kind == SHAPE_POLYGON) {
        msgpack_pack_array(pk, s->shape.nverts);
        for (int i = 0; i < s->shape.nverts; i++) {
            msgpack_pack_array(pk, 2);
            msgpack_pack_double(pk, s->shape.vx[i]);
            msgpack_pack_double(pk, s->shape.vy[i]);
        }
    } else {
        msgpack_pack_array(pk, 5);
        double g[5] = {s->shape.x, s->shape.y, s->shape.w, s->shape.h, s->shape.r};
        for (int i = 0; i < 5; i++)
            msgpack_pack_double(pk, g[i]);
    }
    pack_kv_int(pk, "placed", (int64_t)s->placed);
    pack_kv_int(pk, "expires", (int64_t)s->expires);
    proto_pack_str(pk, "owner");
    proto_pack_str(pk, s->owner);
    if (light) {
        pack_kv_num(pk, "weight", s->weight);
        pack_kv_int(pk, "active", 1);
        return;
    }
    pack_kv_num(pk, "value", s->value);
    pack_kv_num(pk, "covered", s->covered);
    pack_kv_num(pk, "capacity", s->capacity);
    pack_kv_num(pk, "remaining", s->remaining);
    proto_pack_str(pk, "is_covered");
    s->is_covered ? msgpack_pack_true(pk) : msgpack_pack_false(pk);
}

/* ---- stimuli ------------------------------------------------------------------------- */

static void set_owner(stim_t *st, const char *client)
{
    snprintf(st->owner, sizeof st->owner, "%s", client);
}

static ph_err get_expires(call *c, stim_t *st)
{
    int64_t ex = (int64_t)st->expires;
    ph_err err = proto_get_int(c->req, "expires", false, 0, (int64_t)1 << 53, &ex, c->e);
    st->expires = (uint64_t)ex;
    return err;
}

static uint32_t owned_by(const stim_store *ss, const char *owner)
{
    uint32_t n = 0;
    for (uint32_t i = 0; i < stim_count(ss); i++)
        n += strcmp(stim_at(ss, i)->owner, owner) == 0;
    return n;
}

/* client_area refuses a client's stimulus that would take its stimuli past
 * max_stimulus_lattices_per_client, counting `less` cells it gives up (a stimulus it
 * changes). The config's own setup and schedule are bound by the total only. */
static ph_err client_area(call *c, const char *owner, const stim_t *st, uint64_t less)
{
    const sim_t *s = csim(c);
    sim_view v = sim_get_view(s);
    double cap = c->d->cfg->max_stimulus_lattices_per_client * (double)v.w * (double)v.h;
    uint64_t have = stim_area_owned(sim_stimuli(s), owner) - less;
    uint32_t more = stim_area_of(sim_stimuli(s), st);
    if (c->origin == CMD_FROM_CONFIG || (double)(have + more) <= cap)
        return PH_OK;
    return proto_fail(c->e, PH_ELIMIT, "",
                      "client %s's stimuli would cover %llu cells, overlaps counted; at most "
                      "%.0f (max_stimulus_lattices_per_client)",
                      owner, (unsigned long long)(have + more), cap);
}

static ph_err add_stim(call *c, stim_t *st)
{
    uint32_t id, cap = c->d->cfg->max_stimuli_per_client;
    ph_msg m;
    /* The config is the operator, not a client: only the total limit binds it. */
    if (c->origin != CMD_FROM_CONFIG && owned_by(sim_stimuli(csim(c)), c->client) >= cap)
        return proto_fail(c->e, PH_ELIMIT, "",
                          "client %s already has %u stimuli "
                          "(max_stimuli_per_client)",
                          c->client, cap);
    ph_err err = shape_refused(c, &st->shape, false);
    if (err || (err = off_lattice(c, st, false)) || (err = client_area(c, c->client, st, 0)))
        return err;
    if ((err = sim_stim_add(csim(c), st, c->d->cfg->max_stimuli, &id, &m)))
        return core_error(c, err, err == PH_ELIMIT ? "" : shape_field(c, &st->shape, false), &m);
    proto_kv_int(c->r, "stimulus", id);
    return PH_OK;
}

static ph_err h_attract(call *c)
{
    double x, y, radius = 0;
    ph_err err;
    if ((err = proto_get_num(c->req, "x", true, -COORD, COORD, &x, c->e)) ||
        (err = proto_get_num(c->req, "y", true, -COORD, COORD, &y, c->e)) ||
        (err = proto_get_num(c->req, "radius", false, 0, COORD, &radius, c->e)))
        return err;
    stim_t st =
        sim_stim_attract(csim(c), radius > 0 ? shape_disc(x, y, radius) : shape_point(x, y));
    if ((err = proto_get_num(c->req, "value", false, 0, 1e6, &st.value, c->e)) ||
        (err = proto_get_num(c->req, "covered", false, 0, 1e6, &st.covered, c->e)) ||
        (err = proto_get_num(c->req, "capacity", false, 0, 1e12, &st.capacity, c->e)) ||
        (err = get_expires(c, &st)))
        return err;
    set_owner(&st, c->client);
    return add_stim(c, &st);
}

static ph_err h_irradiate(call *c)
{
    shape_t s = shape_point(0, 0);
    double weight = 0.5;
    ph_err err = get_shape(c, "rect", &s);
    if (err || (err = proto_get_num(c->req, "weight", false, -COORD, COORD, &weight, c->e)))
        return err;
    if (s.kind == SHAPE_POINT)
        return proto_fail(c->e, PH_EINVAL, "shape",
                          "a light's shape must be rect, disc or polygon");
    stim_t st = sim_stim_light(s, weight);
    if ((err = get_expires(c, &st)))
        return err;
    set_owner(&st, c->client);
    return add_stim(c, &st);
}

/* not_found refuses an unknown id, saying when no id of this instance can be it: ids
 * are not reused, even across restarts (cmd_stim_base), until they pass STIM_ID_MAX. */
static ph_err not_found(call *c, const stim_store *ss, uint32_t id)
{
    if (stim_wrapped(ss))
        return proto_fail(c->e, PH_ENOTFOUND, "stimulus",
                          "no stimulus with id %u (removed, or from before a restart: this "
                          "instance's ids have passed %u and started again at 1)",
                          id, STIM_ID_MAX);
    if (stim_next_id(ss) == stim_base(ss) + 1)
        return proto_fail(c->e, PH_ENOTFOUND, "stimulus",
                          "no stimulus with id %u: this instance (%016" PRIx64 ") has issued no "
                          "ids yet; an id from before a restart names nothing",
                          id, c->d->instance);
    if (id <= stim_base(ss) || id >= stim_next_id(ss))
        return proto_fail(c->e, PH_ENOTFOUND, "stimulus",
                          "no stimulus with id %u: this instance (%016" PRIx64 ") issued ids %u to "
                          "%u; an id from before a restart names nothing",
                          id, c->d->instance, stim_base(ss) + 1, stim_next_id(ss) - 1);
    return proto_fail(c->e, PH_ENOTFOUND, "stimulus", "no stimulus with id %u (removed)", id);
}

static ph_err find_stim(call *c, uint32_t id, stim_t *out)
{
    const stim_store *ss = sim_stimuli(csim(c));
    const stim_t *st = stim_find(ss, id);
    if (!st)
        return not_found(c, ss, id);
    *out = *st;
    return PH_OK;
}

/* update_stim stores st as stimulus id; moved: by move's x and y (shape_field). */
static ph_err update_stim(call *c, uint32_t id, const stim_t *st, bool moved)
{
    ph_msg m;
    const stim_store *ss = sim_stimuli(csim(c));
    const stim_t *old = stim_find(ss, id);
    ph_err err = shape_refused(c, &st->shape, moved);
    if (err || (err = off_lattice(c, st, moved)) ||
        (old && (err = client_area(c, old->owner, st, stim_area_of(ss, old)))))
        return err;
    if ((err = sim_stim_update(csim(c), id, st, &m)))
        return core_error(c, err, err == PH_ELIMIT ? "" : shape_field(c, &st->shape, moved), &m);
    proto_kv_int(c->r, "stimulus", id);
    return PH_OK;
}

static ph_err h_move(call *c)
{
    ph_err err;
    uint32_t id = get_stim_id(c, &err);
    stim_t st;
    double x, y;
    if (err || (err = find_stim(c, id, &st)) ||
        (err = proto_get_num(c->req, "x", true, -COORD, COORD, &x, c->e)) ||
        (err = proto_get_num(c->req, "y", true, -COORD, COORD, &y, c->e)))
        return err;
    shape_translate(&st.shape, x, y);
    return update_stim(c, id, &st, true);
}

/* change_applies says whether field applies to stimulus st: a change that names a
 * field the stimulus does not have is refused, not stored where nothing reads it. */
static bool change_applies(const stim_t *st, const char *field)
{
    static const char *const attract[] = {"value", "covered", "capacity", "radius", "expires"};
    static const char *const light[] = {"weight", "expires"};
    bool is_attract = st->kind == STIM_ATTRACT;
    const char *const *list = is_attract ? attract : light;
    size_t n = is_attract ? 5 : 2;
    for (size_t i = 0; i < n; i++)
        if (!strcmp(field, list[i]))
            return true;
    /* Sizes: a disc's r, a rect's w and h (an attractant's size is its radius). */
    if (!strcmp(field, "r"))
        return st->shape.kind == SHAPE_DISC;
    if (!strcmp(field, "w") || !strcmp(field, "h"))
        return !is_attract && st->shape.kind == SHAPE_RECT;
    return !strcmp(field, "stimulus") || !strcmp(field, "cmd") || !strcmp(field, "id");
}

/* change_fields refuses a change with nothing to change or with a field that does not
 * apply to the stimulus. */
static ph_err change_fields(call *c, const stim_t *st)
{
    const msgpack_object *req = c->req;
    uint32_t changes = 0;
    char name[48];
    for (uint32_t i = 0; i < req->via.map.size; i++) {
        proto_obj_str(&req->via.map.ptr[i].key, name, sizeof name); /* checked by proto_parse */
        if (!change_applies(st, name))
            return proto_fail(c->e, PH_EINVAL, name, "field '%s' does not apply to a %s %s",
                              name, shape_kind_name(st->shape.kind),
                              st->kind == STIM_LIGHT ? "light" : "attractant");
        changes += strcmp(name, "stimulus") && strcmp(name, "cmd") && strcmp(name, "id");
    }
    if (!changes)
        return proto_fail(c->e, PH_EMISSING, "", "change needs at least one field to change");
    return PH_OK;
}

static ph_err h_change(call *c)
{
    ph_err err;
    uint32_t id = get_stim_id(c, &err);
    stim_t st;
    if (err || (err = find_stim(c, id, &st)) || (err = change_fields(c, &st)))
        return err;
    shape_t *sh = &st.shape;
    double radius = sh->kind == SHAPE_DISC ? sh->r : 0;
    if ((err = proto_get_num(c->req, "value", false, 0, 1e6, &st.value, c->e)) ||
        (err = proto_get_num(c->req, "covered", false, 0, 1e6, &st.covered, c->e)) ||
        (err = proto_get_num(c->req, "capacity", false, 0, 1e12, &st.capacity, c->e)) ||
        (err = proto_get_num(c->req, "weight", false, -COORD, COORD, &st.weight, c->e)) ||
        (err = proto_get_num(c->req, "w", false, 0, COORD, &sh->w, c->e)) ||
        (err = proto_get_num(c->req, "h", false, 0, COORD, &sh->h, c->e)) ||
        (err = proto_get_num(c->req, "r", false, 0, COORD, &sh->r, c->e)) ||
        (err = proto_get_num(c->req, "radius", false, 0, COORD, &radius, c->e)) ||
        (err = get_expires(c, &st)))
        return err;
    if (proto_field(c->req, "radius")) {
        /* An attractant's radius switches it between a point (0) and a disc. */
        sh->kind = radius > 0 ? SHAPE_DISC : SHAPE_POINT;
        sh->r = radius;
    }
    return update_stim(c, id, &st, false);
}

static ph_err h_remove(call *c)
{
    ph_err err;
    uint32_t id = get_stim_id(c, &err);
    ph_msg m;
    if (err)
        return err;
    if (!stim_find(sim_stimuli(csim(c)), id))
        return not_found(c, sim_stimuli(csim(c)), id);
    if ((err = sim_stim_remove(csim(c), id, &m)))
        return core_error(c, err, "stimulus", &m);
    proto_kv_int(c->r, "stimulus", id);
    return PH_OK;
}

static ph_err h_clear(call *c)
{
    char owner[STIM_OWNER_MAX] = "";
    ph_err err = proto_get_str(c->req, "owner", false, owner, sizeof owner, c->e);
    if (err)
        return err;
    /* "" would read as "everyone's": leave the field out for that, so a bug that loses a
     * client's name cannot clear all stimuli. */
    if (proto_field(c->req, "owner") && !owner[0])
        return proto_fail(c->e, PH_EINVAL, "owner",
                          "owner must not be empty; leave it out to clear every stimulus");
    proto_kv_int(c->r, "removed", sim_stim_clear(csim(c), owner[0] ? owner : NULL));
    return PH_OK;
}

static ph_err h_list(call *c)
{
    const stim_store *ss = sim_stimuli(csim(c));
    proto_key(c->r, "stimuli");
    msgpack_pack_array(&c->r->pk, stim_count(ss));
    for (uint32_t i = 0; i < stim_count(ss); i++)
        pack_stimulus(&c->r->pk, stim_at(ss, i));
    return PH_OK;
}

/* ---- population ---------------------------------------------------------------------- */

static ph_err get_count(call *c, uint32_t *n)
{
    int64_t v;
    uint32_t have = sim_particle_count(csim(c)), max = c->d->cfg->max_particles;
    ph_err err = proto_get_int(c->req, "n", true, 1, UINT32_MAX, &v, c->e);
    if (err)
        return err;
    if ((uint64_t)v + have > max)
        return proto_fail(c->e, PH_ELIMIT, "n",
                          "%" PRId64 " more particles would exceed the limit of %u (%u now)", v,
                          max, have);
    *n = (uint32_t)v;
    return PH_OK;
}

/* no_room refuses n more particles than the lattice has cells for, before the core
 * looks for free cells over the whole lattice to find as much. */
static ph_err no_room(call *c, uint32_t n)
{
    sim_view v = sim_get_view(csim(c));
    uint64_t cells = (uint64_t)v.w * (uint64_t)v.h, have = sim_particle_count(csim(c));
    if (n <= cells - (have < cells ? have : cells))
        return PH_OK;
    return proto_fail(c->e, PH_ENOSPACE, "n",
                      "no room for %u particles: the %dx%d lattice has %" PRIu64 " cells, %" PRIu64
                      " of them taken",
                      n, v.w, v.h, cells, have);
}

static ph_err report_population(call *c, ph_err err, const ph_msg *m, const char *key, uint32_t n,
                                const char *field)
{
    if (err)
        return core_error(c, err, field, m);
    proto_kv_int(c->r, key, n);
    proto_kv_int(c->r, "particles", sim_particle_count(csim(c)));
    return PH_OK;
}

static ph_err h_place(call *c)
{
    uint32_t n = 0;
    char where[16] = "all";
    ph_err err = get_count(c, &n);
    if (err || (err = proto_get_str(c->req, "where", false, where, sizeof where, c->e)))
        return err;
    shape_t s = shape_point(0, 0);
    sim_place_kind kind;
    if (!strcmp(where, "all"))
        kind = SIM_PLACE_ALL;
    else if (!strcmp(where, "start"))
        kind = SIM_PLACE_START;
    else if (!strcmp(where, "shape"))
        kind = SIM_PLACE_SHAPE;
    else
        return proto_fail(c->e, PH_EINVAL, "where",
                          "where must be \"all\", \"start\" or \"shape\"");
    if (kind == SIM_PLACE_SHAPE &&
        ((err = get_shape(c, "disc", &s)) || (err = shape_refused(c, &s, false))))
        return err;
    if ((err = no_room(c, n)))
        return err;
    ph_msg m;
    err = sim_place(csim(c), kind, &s, n, &m);
    return report_population(c, err, &m, "placed", n,
                             err == PH_ENOSPACE ? "n" : shape_field(c, &s, false));
}

static ph_err h_add_blob(call *c)
{
    uint32_t n = 0;
    double x, y;
    ph_err err = get_count(c, &n);
    if (err || (err = proto_get_num(c->req, "x", true, -COORD, COORD, &x, c->e)) ||
        (err = proto_get_num(c->req, "y", true, -COORD, COORD, &y, c->e)))
        return err;
    sim_view v = sim_get_view(csim(c));
    bool off_x = !(x >= 0 && x <= v.w - 1), off_y = !(y >= 0 && y <= v.h - 1);
    if (!off_x && !off_y && (err = no_room(c, n)))
        return err;
    ph_msg m;
    err = sim_add_blob(csim(c), x, y, n, &m);
    /* Past its centre, what the core refuses is the blob's size (the disc n makes). */
    return report_population(c, err, &m, "added", n, off_x ? "x" : off_y ? "y" : "n");
}

static ph_err h_remove_particles(call *c)
{
    shape_t s = shape_point(0, 0);
    uint32_t removed = 0;
    ph_msg m;
    ph_err err = get_shape(c, "rect", &s);
    if (err || (err = shape_refused(c, &s, false)))
        return err;
    err = sim_remove_particles(csim(c), &s, &removed, &m);
    return report_population(c, err, &m, "removed", removed, shape_field(c, &s, false));
}

static ph_err walls(call *c, bool wall)
{
    shape_t s = shape_point(0, 0);
    uint32_t removed = 0;
    ph_msg m;
    ph_err err = get_shape(c, "rect", &s);
    if (err || (err = shape_refused(c, &s, false)))
        return err;
    err = sim_set_walls(csim(c), &s, wall, &removed, &m);
    return report_population(c, err, &m, "removed", removed, shape_field(c, &s, false));
}

static ph_err h_add_walls(call *c)
{
    return walls(c, true);
}

static ph_err h_clear_walls(call *c)
{
    return walls(c, false);
}

/* ---- parameters ---------------------------------------------------------------------- */

static ph_err param_value(call *c, const char *name, const msgpack_object *v, double *out)
{
    const param_info *pi = params_find(name);
    if (!pi)
        return proto_fail(c->e, PH_EUNKNOWN, "name", "unknown parameter '%s'", name);
    /* One rule for booleans everywhere: msgpack true or false, never 0 or 1. */
    if (pi->type == PARAM_BOOL) {
        if (v->type != MSGPACK_OBJECT_BOOLEAN)
            return proto_fail(c->e, PH_ETYPE, "value", "parameter %s needs true or false", name);
        *out = v->via.boolean;
        return PH_OK;
    }
    if (v->type == MSGPACK_OBJECT_FLOAT32 || v->type == MSGPACK_OBJECT_FLOAT64) {
        if (!isfinite(v->via.f64))
            return proto_fail(c->e, PH_ERANGE, "value", "parameter %s must be finite", name);
    }
    if (!proto_obj_num(v, out))
        return proto_fail(c->e, PH_ETYPE, "value", "parameter %s needs a finite number", name);
    return PH_OK;
}

static ph_err h_set(call *c)
{
    params_t p = *sim_params(csim(c));
    const msgpack_object *many = proto_field(c->req, "params");
    char name[32];
    ph_msg m;
    ph_err err;
    if (many) {
        if (proto_field(c->req, "name") || proto_field(c->req, "value"))
            return proto_fail(c->e, PH_EINVAL, "params",
                              "give \"params\": {name: value} or "
                              "\"name\" and \"value\", not both");
        for (uint32_t i = 0; i < many->via.map.size; i++) {
            double v;
            if (!proto_obj_str(&many->via.map.ptr[i].key, name, sizeof name))
                return proto_str_refused(c->e, "params", "a parameter name",
                                         &many->via.map.ptr[i].key, sizeof name);
            if ((err = param_value(c, name, &many->via.map.ptr[i].val, &v)))
                return err;
            if ((err = params_set(&p, name, v, &m)))
                return core_error(c, err, name, &m);
        }
    } else {
        const msgpack_object *v = proto_field(c->req, "value");
        double value;
        if ((err = proto_get_str(c->req, "name", true, name, sizeof name, c->e)))
            return err;
        if (!v)
            return proto_fail(c->e, PH_EMISSING, "value", "missing field 'value'");
        if ((err = param_value(c, name, v, &value)))
            return err;
        if ((err = params_set(&p, name, value, &m)))
            return core_error(c, err, "value", &m);
    }
    if ((err = sim_set_params(csim(c), &p, &m)))
        return core_error(c, err, "", &m);
    return PH_OK;
}

static void pack_param(msgpack_packer *pk, const params_t *p, const param_info *pi)
{
    double v = 0;
    params_get(p, pi->name, &v, NULL);
    if (pi->type == PARAM_BOOL)
        v ? msgpack_pack_true(pk) : msgpack_pack_false(pk);
    else
        msgpack_pack_double(pk, v);
}

/* pack_info packs what the parameter table says of one parameter (get "describe"), so
 * that a client (physarum-web's sliders) shows the daemon's ranges, not copies of them. */
static void pack_info(msgpack_packer *pk, const param_info *pi)
{
    bool real = pi->type == PARAM_REAL;
    msgpack_pack_map(pk, real ? 6 : 3);
    proto_pack_str(pk, "type");
    proto_pack_str(pk, real ? "number" : "boolean");
    proto_pack_str(pk, "unit");
    proto_pack_str(pk, pi->unit);
    proto_pack_str(pk, "help");
    proto_pack_str(pk, pi->help);
    if (!real)
        return;
    proto_pack_str(pk, "min");
    msgpack_pack_double(pk, pi->min);
    proto_pack_str(pk, "max");
    msgpack_pack_double(pk, pi->max);
    proto_pack_str(pk, "min_open");
    pi->min_open ? msgpack_pack_true(pk) : msgpack_pack_false(pk);
}

static ph_err h_get(call *c)
{
    char name[32] = "";
    bool describe = false;
    ph_err err = proto_get_str(c->req, "name", false, name, sizeof name, c->e);
    const msgpack_object *d = proto_field(c->req, "describe");
    if (err)
        return err;
    if (d) /* the table made it a boolean */
        describe = d->via.boolean;
    if (describe && !name[0]) {
        proto_key(c->r, "info");
        msgpack_pack_map(&c->r->pk, params_count());
        for (int i = 0; i < params_count(); i++) {
            proto_pack_str(&c->r->pk, params_info(i)->name);
            pack_info(&c->r->pk, params_info(i));
        }
    }
    const params_t *p = sim_params(csim(c));
    if (name[0]) {
        const param_info *pi = params_find(name);
        if (!pi)
            return proto_fail(c->e, PH_EUNKNOWN, "name", "unknown parameter '%s'", name);
        proto_kv_str(c->r, "name", name);
        proto_key(c->r, "value");
        pack_param(&c->r->pk, p, pi);
        if (describe) {
            proto_key(c->r, "info");
            pack_info(&c->r->pk, pi);
        }
        return PH_OK;
    }
    proto_key(c->r, "params");
    msgpack_pack_map(&c->r->pk, params_count());
    for (int i = 0; i < params_count(); i++) {
        proto_pack_str(&c->r->pk, params_info(i)->name);
        pack_param(&c->r->pk, p, params_info(i));
    }
    return PH_OK;
}

/* ---- run control --------------------------------------------------------------------- */

static ph_err set_mode(call *c, cfg_mode mode)
{
    /* Leaving lockstep or paused for running answers the queued step requests (world.h). */
    if (world_set_mode(c->d->world, mode))
        c->d->status_dirty = true;
    proto_kv_str(c->r, "mode", cfg_mode_name(mode));
    return PH_OK;
}

static ph_err h_pause(call *c)
{
    return set_mode(c, CFG_PAUSED);
}

static ph_err h_resume(call *c)
{
    return set_mode(c, CFG_RUNNING);
}

static ph_err h_lockstep(call *c)
{
    return set_mode(c, CFG_LOCKSTEP);
}

/* get_hz reads a rate that is 0 or at least MIN_HZ: a tiny positive rate would put the
 * next deadline centuries away. */
static ph_err get_hz(call *c, const char *key, bool required, double hi, double *out)
{
    ph_err err = proto_get_num(c->req, key, required, 0, hi, out, c->e);
    if (!err && *out > 0 && *out < CFG_MIN_HZ)
        return proto_fail(c->e, PH_ERANGE, key, "%s must be 0 or in [%g, %g], got %g", key,
                          CFG_MIN_HZ, hi, *out);
    return err;
}

static ph_err h_rate(call *c)
{
    double rate;
    ph_err err = get_hz(c, "steps_per_s", true, 1e6, &rate);
    if (err)
        return err;
    world_set_rate(c->d->world, rate);
    c->d->status_dirty = true;
    proto_kv_num(c->r, "rate", rate);
    return PH_OK;
}

static ph_err h_step(call *c)
{
    int64_t n = 1;
    ph_err err = proto_get_int(c->req, "n", false, 1, INT64_MAX, &n, c->e);
    if (err)
        return err;
    if (n > c->d->cfg->max_step)
        return proto_fail(c->e, PH_ELIMIT, "n", "%" PRId64 " steps exceed commands.max_step %u", n,
                          c->d->cfg->max_step);
    if (c->origin == CMD_FROM_CONFIG)
        return proto_fail(c->e, PH_EINVAL, "",
                          "step cannot be scheduled; use run.mode and the schedule");
    if (world_mode(c->d->world) == CFG_RUNNING)
        return proto_fail(c->e, PH_ESTATE, "",
                          "step needs the daemon paused or in lockstep; "
                          "send pause or lockstep first");
    if (world_barrier_count(c->d->world)) {
        world_barrier_wanted(c->d->world); /* its silent members hold this client up */
        return proto_fail(c->e, PH_ESTATE, "",
                          "the barrier has %u members, who step the world together: join it "
                          "(barrier_join) and send barrier_step",
                          world_barrier_count(c->d->world));
    }
    char why[160];
    const char *full = world_step_room(c->d->world, c->client, why, sizeof why);
    if (full)
        return proto_fail(c->e, PH_ELIMIT, "", "%s", full);
    c->steps = (uint64_t)n;
    return PH_OK;
}

/* ---- the barrier (world.h, PROTOCOL.md "The barrier") ------------------------------------ */

#define BARRIER_MAX_COMMANDS 64

static const command *find_command(const char *name);

/* Commands that cannot ride in a barrier_step: run control, load (it replaces the world
 * and answers every waiting member: run from inside the round it ended, it left the
 * barrier starting a member whose request was gone, SIGSEGV) and the barrier itself would
 * change the round they are part of; the queries whose replies grow with the world
 * (frame, list, blobs, snapshots) would make one request's reply 64 times theirs (64
 * lists of 1,024 polygons: 78 MB). */
static const char *const unbatched[] = {
    "step",         "reset",         "pause",        "resume", "lockstep", "rate",
    "barrier_join", "barrier_leave", "barrier_step", "load",   "frame",    "list",
    "blobs",        "snapshots",     NULL};

static void pack_members(call *c)
{
    const world_t *w = c->d->world;
    bool waiting;
    proto_key(c->r, "members");
    msgpack_pack_array(&c->r->pk, world_barrier_count(w));
    for (uint32_t i = 0; i < world_barrier_count(w); i++)
        proto_pack_str(&c->r->pk, world_barrier_at(w, i, &waiting));
}

static ph_err h_barrier_join(call *c)
{
    int64_t quorum = 1;
    uint32_t cap = c->d->cfg->max_barrier_members;
    ph_err err = proto_get_int(c->req, "quorum", false, 1, 1024, &quorum, c->e);
    if (err)
        return err;
    if (quorum > cap)
        return proto_fail(c->e, PH_ERANGE, "quorum",
                          "a quorum of %" PRId64 " can never be reached: the barrier takes at "
                          "most %u members (commands.max_barrier_members)",
                          quorum, cap);
    if (c->origin == CMD_FROM_CONFIG)
        return proto_fail(c->e, PH_EINVAL, "", "the config cannot join the barrier");
    char why[160];
    if ((err = world_barrier_join(c->d->world, c->client, (uint32_t)quorum, why, sizeof why)))
        return proto_fail(c->e, err, "", "%s", why);
    pack_members(c);
    proto_kv_int(c->r, "quorum", world_barrier_quorum(c->d->world));
    proto_kv_bool(c->r, "started", world_barrier_started(c->d->world));
    proto_kv_num(c->r, "timeout_s", c->d->cfg->barrier_timeout_s);
    return PH_OK;
}

static ph_err h_barrier_leave(call *c)
{
    if (!world_barrier_leave(c->d->world, c->client, "its member left the barrier"))
        return proto_fail(c->e, PH_ESTATE, "", "%s is not a member of the barrier", c->client);
    pack_members(c);
    return PH_OK;
}

/* A barrier_step's commands run in one go, before its step, and nothing else is served
 * meanwhile: 64 walls over the lattice cost 263 ms at 1024 x 1024, and another client's
 * status waited as long. What they may work over is bounded, in lattices' worth of cells
 * (as the costliest command on its own works over one), read from their fields alone. */
#define BARRIER_MAX_LATTICES 2

/* box_cells: the cells of s's bounding box on the lattice, as the core scans it. */
static uint64_t box_cells(const call *c, const shape_t *s)
{
    sim_view v = sim_get_view(csim(c));
    int x0, y0, x1, y1;
    if (!shape_bounds(s, v.w, v.h, &x0, &y0, &x1, &y1))
        return 0;
    return (uint64_t)(x1 - x0 + 1) * (uint64_t)(y1 - y0 + 1);
}

static bool entry_num(const msgpack_object *q, const char *name, double *v)
{
    const msgpack_object *o = proto_field(q, name);
    return o && proto_obj_num(o, v) && isfinite(*v);
}

/* entry_shape reads the shape a batched request q gives, as its command would; false when
 * it gives none the command would take (it is refused, cheaply, when it runs). */
static bool entry_shape(const call *c, const msgpack_object *q, const char *kind, shape_t *s)
{
    proto_error scratch = {PH_OK, "", {""}};
    call in = *c;
    in.req = q, in.e = &scratch; /* its errors are its own, when it runs */
    return get_shape(&in, kind, s) == PH_OK;
}

/* entry_stim_cells: the cells a move or change of q's stimulus works over, with the
 * position or sizes q gives; a stimulus not there yet (placed earlier in the batch) may
 * be any size: the lattice. */
static uint64_t entry_stim_cells(const call *c, const msgpack_object *q, bool move, uint64_t all)
{
    double id, x, y, v;
    const stim_t *st = entry_num(q, "stimulus", &id) && id >= 1 && id <= UINT32_MAX
                           ? stim_find(sim_stimuli(csim(c)), (uint32_t)id)
                           : NULL;
    if (!st)
        return all;
    shape_t s = st->shape;
    if (move && entry_num(q, "x", &x) && entry_num(q, "y", &y))
        shape_translate(&s, x, y);
    if (!move) {
        entry_num(q, "r", &s.r), entry_num(q, "w", &s.w), entry_num(q, "h", &s.h);
        if (entry_num(q, "radius", &v))
            s.kind = v > 0 ? SHAPE_DISC : SHAPE_POINT, s.r = v;
    }
    return box_cells(c, &s);
}

/* entry_cells bounds the cells a batched request works over: its shape's box; the
 * lattice for what searches or reads all of it (add_blob, place, save, status with its
 * hash); none for the rest, whose work does not grow with the world. */
static uint64_t entry_cells(const call *c, const msgpack_object *q, const char *cmd)
{
    sim_view v = sim_get_view(csim(c));
    uint64_t all = (uint64_t)v.w * (uint64_t)v.h;
    double x, y, r = 0;
    shape_t s;
    if (!strcmp(cmd, "attract")) {
        if (!entry_num(q, "x", &x) || !entry_num(q, "y", &y))
            return 0;
        entry_num(q, "radius", &r);
        s = r > 0 ? shape_disc(x, y, r) : shape_point(x, y);
        return box_cells(c, &s);
    }
    if (!strcmp(cmd, "irradiate") || !strcmp(cmd, "add_walls") || !strcmp(cmd, "clear_walls") ||
        !strcmp(cmd, "remove_particles"))
        return entry_shape(c, q, "rect", &s) ? box_cells(c, &s) : 0;
    if (!strcmp(cmd, "move") || !strcmp(cmd, "change"))
        return entry_stim_cells(c, q, cmd[0] == 'm', all);
    if (!strcmp(cmd, "status")) {
        const msgpack_object *o = proto_field(q, "hash");
        return o && o->type == MSGPACK_OBJECT_BOOLEAN && o->via.boolean ? all : 0;
    }
    return !strcmp(cmd, "place") || !strcmp(cmd, "add_blob") || !strcmp(cmd, "save") ? all : 0;
}

/* check_batch refuses a barrier_step whose commands could not run: not requests, unknown,
 * commands that cannot ride in a barrier_step, or more work than BARRIER_MAX_LATTICES.
 * Their fields are checked when they run, against the world as it is then. */
static ph_err check_batch(call *c, const msgpack_object *list)
{
    sim_view v = sim_get_view(csim(c));
    uint64_t cells = 0, cap = BARRIER_MAX_LATTICES * (uint64_t)v.w * (uint64_t)v.h;
    if (list->via.array.size > BARRIER_MAX_COMMANDS)
        return proto_fail(c->e, PH_ELIMIT, "commands",
                          "%u commands in one barrier_step; at most %d", list->via.array.size,
                          BARRIER_MAX_COMMANDS);
    for (uint32_t i = 0; i < list->via.array.size; i++) {
        const msgpack_object *q = &list->via.array.ptr[i], *name;
        char cmd[32];
        if (q->type != MSGPACK_OBJECT_MAP)
            return proto_fail(c->e, PH_ETYPE, "commands", "commands[%u] must be a request map", i);
        if (!(name = proto_field(q, "cmd")))
            return proto_fail(c->e, PH_EMISSING, "commands",
                              "commands[%u] needs \"cmd\", the command's name", i);
        if (!proto_obj_str(name, cmd, sizeof cmd)) {
            char label[40];
            snprintf(label, sizeof label, "commands[%u].cmd", i);
            return proto_str_refused(c->e, "commands", label, name, sizeof cmd);
        }
        if (!find_command(cmd))
            return proto_fail(c->e, PH_EUNKNOWN, "commands", "commands[%u]: unknown command '%s'",
                              i, cmd);
        for (const char *const *u = unbatched; *u; u++)
            if (!strcmp(cmd, *u))
                return proto_fail(c->e, PH_EINVAL, "commands",
                                  "commands[%u]: %s cannot run inside a barrier_step", i, cmd);
        if ((cells += entry_cells(c, q, cmd)) > cap)
            return proto_fail(c->e, PH_ELIMIT, "commands",
                              "commands[0..%u] work over %" PRIu64 " cells, more than %d "
                              "lattices of %dx%d (%" PRIu64 "): send the rest in the next "
                              "barrier_step",
                              i, cells, BARRIER_MAX_LATTICES, v.w, v.h, cap);
    }
    return PH_OK;
}

static ph_err h_barrier_step(call *c)
{
    int64_t n = 1;
    const msgpack_object *list = proto_field(c->req, "commands");
    ph_err err = proto_get_int(c->req, "n", false, 1, INT64_MAX, &n, c->e);
    if (err || (list && (err = check_batch(c, list))))
        return err;
    if (n > c->d->cfg->max_step)
        return proto_fail(c->e, PH_ELIMIT, "n", "%" PRId64 " steps exceed commands.max_step %u", n,
                          c->d->cfg->max_step);
    if (c->origin == CMD_FROM_CONFIG)
        return proto_fail(c->e, PH_EINVAL, "", "barrier_step cannot be scheduled");
    if (world_mode(c->d->world) == CFG_RUNNING)
        return proto_fail(c->e, PH_ESTATE, "",
                          "barrier_step needs the daemon paused or in lockstep; "
                          "send lockstep first");
    char why[200];
    if ((err = world_barrier_room(c->d->world, c->client, why, sizeof why)))
        return proto_fail(c->e, err, "", "%s", why);
    if (list && list->via.array.size) {
        msgpack_sbuffer sb;
        msgpack_packer pk;
        msgpack_sbuffer_init(&sb);
        msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
        msgpack_pack_object(&pk, *list);
        c->batch = sb.data, c->batch_len = sb.size;
    }
    c->steps = (uint64_t)n;
    c->barrier = true;
    return PH_OK;
}

static ph_err h_reset(call *c)
{
    int64_t seed = (int64_t)world_seed(c->d->world);
    ph_err err = proto_get_int(c->req, "seed", false, 0, (int64_t)CFG_SEED_MAX, &seed, c->e);
    ph_msg m;
    if (err)
        return err;
    if (world_in_setup(c->d->world))
        return proto_fail(c->e, PH_ESTATE, "", "reset cannot run inside the setup");
    if ((err = cmd_reset(c->d, (uint64_t)seed, &m)))
        return core_error(c, err, "", &m);
    proto_kv_int(c->r, "seed", seed);
    return PH_OK;
}

/* h_telemetry changes what is published, within the configured limits. Every field is
 * read into a copy and checked, with the copy as a whole, before any is applied. */
static ph_err h_telemetry(call *c)
{
    cfg_t *cfg = c->d->cfg;
    cfg_live next = cfg->live;
    size_t n;
    const cfg_live_row *rows = cfg_live_rows(&n);
    ph_err err;
    for (size_t i = 0; i < n; i++) {
        char *at = (char *)&next + rows[i].offset;
        if (rows[i].hz) {
            if ((err = get_hz(c, rows[i].name, false, rows[i].hi, (double *)(void *)at)))
                return err;
            continue;
        }
        uint32_t *u = (uint32_t *)(void *)at;
        int64_t v = *u;
        if ((err = proto_get_int(c->req, rows[i].name, false, (int64_t)rows[i].lo,
                                 (int64_t)rows[i].hi, &v, c->e)))
            return err;
        *u = (uint32_t)v;
    }
    char why[160];
    const char *field = cfg_check_live(&next, cfg, &err, why, sizeof why);
    if (field)
        return proto_fail(c->e, err, field, "%s", why);
    /* As at start (main.c): settings that publish no frames need not fit one. */
    sim_view v = sim_get_view(csim(c));
    bool frames = next.frame_hz > 0 || next.frame_every > 0;
    field = frames ? tele_frame_misfit(v.w, v.h, next.frame_max_bytes, next.frame_downsample,
                                       why, sizeof why)
                   : NULL;
    if (field) /* such settings could never publish a frame */
        return proto_fail(c->e, PH_EINVAL,
                          proto_field(c->req, field) ? field
                          : !strcmp(field, "frame_downsample") ? "frame_max_bytes"
                                                               : "frame_downsample",
                          "%s", why);
    cfg->live = next;
    for (size_t i = 0; i < n; i++) {
        const char *at = (const char *)&next + rows[i].offset;
        if (rows[i].hz)
            proto_kv_num(c->r, rows[i].name, *(const double *)(const void *)at);
        else
            proto_kv_int(c->r, rows[i].name, *(const uint32_t *)(const void *)at);
    }
    return PH_OK;
}

/* ---- snapshots ----------------------------------------------------------------------- */

/* pack_persistence adds what status says of persistence: off, or the last durable
 * step, the last snapshot, the journal's size and its last error. */
static void pack_persistence(const physd *d, proto_reply *r)
{
    persist_status st;
    persist_get_status(d->persist, &st);
    proto_kv_bool(r, "persistence", st.on);
    if (!st.on)
        return;
    proto_kv_int(r, "durable_step", (int64_t)st.durable_step);
    proto_kv_str(r, "last_snapshot", st.last_snapshot);
    proto_kv_int(r, "journal_bytes", (int64_t)st.journal_bytes);
    proto_kv_int(r, "generation", (int64_t)st.generation);
    proto_kv_str(r, "persistence_error", st.error);
}

static void pack_saved(call *c, const persist_saved *s)
{
    char hex[24];
    proto_kv_str(c->r, "name", s->name);
    proto_kv_int(c->r, "snapshot_step", (int64_t)s->step);
    snprintf(hex, sizeof hex, "%016" PRIx64, s->state_hash);
    proto_kv_str(c->r, "state_hash", hex);
    proto_kv_int(c->r, "bytes", (int64_t)s->bytes);
}

/* get_name reads the "name" field and refuses one that is not a snapshot name. */
static ph_err get_name(call *c, bool required, char *name, size_t cap)
{
    char why[160];
    ph_err err = proto_get_str(c->req, "name", required, name, cap, c->e);
    if (err)
        return err;
    if ((required || proto_field(c->req, "name")) && !persist_name_check(name, why, sizeof why))
        return proto_fail(c->e, PH_EINVAL, "name", "%s", why);
    return PH_OK;
}

static ph_err h_save(call *c)
{
    char name[PERSIST_NAME_MAX + 2] = "";
    persist_saved s;
    ph_msg m;
    ph_err err = get_name(c, false, name, sizeof name);
    if (err)
        return err;
    if ((err = persist_save(c->d, c->client ? c->client : "", name, &s, &m)))
        return core_error(c, err, err == PH_EINVAL ? "name" : "", &m);
    pack_saved(c, &s);
    return PH_OK;
}

static ph_err h_load(call *c)
{
    char name[PERSIST_NAME_MAX + 2] = "";
    bool any = false;
    persist_saved s;
    ph_msg m;
    ph_err err = get_name(c, true, name, sizeof name);
    if (err || (err = proto_get_bool(c->req, "ignore_config_hash", false, &any, c->e)))
        return err;
    if (world_in_setup(c->d->world))
        return proto_fail(c->e, PH_ESTATE, "", "load cannot run inside the setup");
    if ((err = persist_load(c->d, c->client ? c->client : "", name, any, &s, &m)))
        return core_error(c, err, err == PH_EINVAL || err == PH_ENOTFOUND ? "name" : "", &m);
    pack_saved(c, &s);
    c->d->status_dirty = true;
    return PH_OK;
}

#define LIST_MAX 256 /* snapshots listed in one reply */

static ph_err h_snapshots(call *c)
{
    if (!c->d->persist)
        return proto_fail(c->e, PH_ESTATE, "", "persistence is off: start the daemon with "
                          "--data-dir DIR or persistence.dir");
    persist_entry *e = malloc(LIST_MAX * sizeof *e);
    size_t total = 0;
    if (!e)
        return proto_fail(c->e, PH_ENOMEM, "", "no memory for the list");
    size_t n = persist_list(c->d->persist, e, LIST_MAX, &total);
    proto_key(c->r, "snapshots");
    msgpack_pack_array(&c->r->pk, (uint32_t)n);
    for (size_t i = 0; i < n; i++) {
        msgpack_packer *pk = &c->r->pk;
        msgpack_pack_map(pk, 6);
        proto_pack_str(pk, "name");
        proto_pack_str(pk, e[i].name);
        proto_pack_str(pk, "automatic");
        e[i].automatic ? msgpack_pack_true(pk) : msgpack_pack_false(pk);
        pack_kv_int(pk, "step", (int64_t)e[i].step);
        pack_kv_int(pk, "bytes", (int64_t)e[i].bytes);
        pack_kv_num(pk, "mtime", e[i].mtime);
        proto_pack_str(pk, "valid");
        e[i].valid ? msgpack_pack_true(pk) : msgpack_pack_false(pk);
    }
    proto_kv_int(c->r, "total", (int64_t)total);
    free(e);
    return PH_OK;
}

/* ---- queries ------------------------------------------------------------------------- */

/* pack_threads says how the model steps: the pool's threads, the last step's, and what
 * the tuner measured (tune.h; 0 before its first measurement, or when run.split_cells
 * fixes the choice). */
static void pack_threads(const physd *d, proto_reply *r)
{
    const sim_t *sim = world_sim(d->world);
    sim_tuning t = sim_get_tuning(sim);
    proto_kv_int(r, "threads", world_threads(d->world));
    proto_kv_int(r, "step_threads", sim_step_threads(sim));
    proto_kv_int(r, "step_ns_1_thread", (int64_t)t.alone_ns);
    proto_kv_int(r, "step_ns_threads", (int64_t)t.pool_ns);
}

static ph_err h_status(call *c)
{
    physd *d = c->d;
    char hex[24]; /* "instance" is in every reply (proto_finish) */
    const world_t *w = d->world;
    sim_t *sim = world_sim(w);
    proto_kv_str(c->r, "mode", cfg_mode_name(world_mode(w)));
    proto_kv_num(c->r, "rate", world_rate(w));
    proto_kv_int(c->r, "particles", sim_particle_count(sim));
    /* Status is polled often: it reports the last analysis rather than forcing one. */
    proto_kv_int(c->r, "blobs", world_blob_count(w));
    proto_kv_int(c->r, "blobs_step", world_blob_step(w));
    proto_kv_int(c->r, "stimuli", stim_count(sim_stimuli(sim)));
    proto_kv_int(c->r, "seed", (int64_t)world_seed(w));
    proto_kv_int(c->r, "clients", d->clients);
    proto_kv_int(c->r, "commands_served", (int64_t)d->served);
    proto_kv_int(c->r, "commands_rejected", (int64_t)d->rejected);
    proto_kv_str(c->r, "auth", d->cfg->curve ? "curve" : "none");
    proto_kv_int(c->r, "clients_refused", (int64_t)d->refused);
    proto_kv_int(c->r, "stimuli_released", (int64_t)d->released);
    proto_kv_int(c->r, "connections", d->net.connections);
    proto_kv_int(c->r, "connections_refused", (int64_t)d->net.connections_refused);
    proto_kv_int(c->r, "connections_shed", (int64_t)d->net.connections_shed);
    proto_kv_int(c->r, "held_in_bytes", (int64_t)d->net.in_held);
    proto_kv_int(c->r, "held_out_bytes", (int64_t)d->net.out_held);
    proto_kv_int(c->r, "queued_steps", world_queued(w));
    proto_kv_int(c->r, "barrier_members", world_barrier_count(w));
    proto_kv_int(c->r, "frames_too_large",
                 d->tele ? (int64_t)tele_get_stats(d->tele).frames_skipped : 0);
    bool want_hash = false;
    ph_err err = proto_get_bool(c->req, "hash", false, &want_hash, c->e);
    if (err)
        return err;
    if (want_hash) { /* hashing the whole state costs about 0.1 ms at paper scale */
        snprintf(hex, sizeof hex, "%016" PRIx64, sim_hash(sim));
        proto_kv_str(c->r, "state_hash", hex);
    }
    snprintf(hex, sizeof hex, "%016" PRIx64, d->cfg->hash);
    proto_kv_str(c->r, "config_hash", hex);
    pack_threads(d, c->r);
    proto_kv_int(c->r, "width", sim_get_view(sim).w);
    proto_kv_int(c->r, "height", sim_get_view(sim).h);
    pack_persistence(d, c->r);
    return PH_OK;
}

static ph_err h_blobs(call *c)
{
    world_blobs_now(c->d->world);
    persist_sync(c->d->persist); /* the analysis the reply shows is on disk first */
    pack_blobs(c->d, c->r);
    return PH_OK;
}

static ph_err h_frame(call *c)
{
    frame_spec fs = frame_default_spec();
    char kind[16] = "flux";
    int64_t v;
    ph_err err = proto_get_str(c->req, "kind", false, kind, sizeof kind, c->e);
    if (err)
        return err;
    if (strcmp(kind, "flux") && strcmp(kind, "occupancy") && strcmp(kind, "walls"))
        return proto_fail(c->e, PH_EINVAL, "kind",
                          "kind must be \"flux\", \"occupancy\" or \"walls\"");
    fs.kind = !strcmp(kind, "flux") ? FRAME_FLUX : !strcmp(kind, "walls") ? FRAME_WALLS
                                                                        : FRAME_OCCUPANCY;
    const char *ints[] = {"x0", "y0", "w", "h", "downsample"};
    int *dst[] = {&fs.x0, &fs.y0, &fs.w, &fs.h, &fs.downsample};
    int crop = 0;
    for (int i = 0; i < 4; i++)
        crop += proto_field(c->req, ints[i]) != NULL;
    for (int i = 0; crop && crop < 4 && i < 4; i++) /* a half-given crop is a mistake */
        if (!proto_field(c->req, ints[i]))
            return proto_fail(c->e, PH_EMISSING, ints[i],
                              "a crop needs all of x0, y0, w and h (or none): '%s' is missing",
                              ints[i]);
    for (int i = 0; i < 5; i++) {
        v = *dst[i];
        if ((err = proto_get_int(c->req, ints[i], false, 0, 1 << 20, &v, c->e)))
            return err;
        *dst[i] = (int)v;
    }
    if (proto_field(c->req, "scale")) {
        fs.auto_scale = false;
        if ((err = proto_get_num(c->req, "scale", true, 1e-30, 1e30, &fs.scale, c->e)))
            return err;
    }
    sim_view view = sim_get_view(csim(c));
    frame_info fi;
    ph_msg m;
    if ((err = frame_size(&view, &fs, &fi, &m)))
        return core_error(c, err,
                          fs.x0 >= view.w   ? "x0"
                          : fs.y0 >= view.h ? "y0"
                          : fs.x0 + fs.w > view.w ? "w"
                                                  : "h",
                          &m);
    size_t n = (size_t)fi.out_w * fi.out_h;
    if (n > c->d->cfg->max_frame_bytes)
        return proto_fail(c->e, PH_ELIMIT, "downsample",
                          "a %dx%d frame exceeds max_frame_bytes %u: downsample or crop", fi.out_w,
                          fi.out_h, c->d->cfg->max_frame_bytes);
    uint8_t *px = malloc(n ? n : 1);
    if (!px)
        return proto_fail(c->e, PH_ENOMEM, "", "no memory for the frame");
    frame_render(&view, &fs, px, n, &fi, &m);
    proto_kv_str(c->r, "kind", kind);
    proto_kv_int(c->r, "width", fi.out_w);
    proto_kv_int(c->r, "height", fi.out_h);
    proto_kv_int(c->r, "x0", fi.x0);
    proto_kv_int(c->r, "y0", fi.y0);
    proto_kv_int(c->r, "downsample", fs.downsample);
    proto_kv_num(c->r, "scale", fi.scale);
    proto_key(c->r, "data");
    msgpack_pack_bin(&c->r->pk, n);
    msgpack_pack_bin_body(&c->r->pk, px, n);
    free(px);
    return PH_OK;
}

/* ---- the table ----------------------------------------------------------------------- */

/* Each field's type, range and whether it is required: validate_fields checks every
 * field given against it before the handler runs, and tests/daemon/cmd_test.c derives
 * its cases from it (cmd_info). Handlers check only what depends on other fields or on
 * the state (a shape's own fields, config limits, the lattice). */
#define NUM(n, lo, hi) {n, CMD_NUM, lo, hi, false, false}
#define NUMO(n, lo, hi) {n, CMD_NUM, lo, hi, false, true} /* open interval */
#define INT(n, lo, hi) {n, CMD_INT, lo, hi, false, false}
#define STR(n) {n, CMD_STR, 0, 0, false, false}
#define SHAPE_FIELDS                                                                               \
    STR("shape"), NUM("x", -COORD, COORD), NUM("y", -COORD, COORD), NUM("w", 0, COORD),          \
        NUM("h", 0, COORD), NUM("r", 0, COORD), {"points", CMD_POINTS, 0, 0, false, false}
#define STIM_ID {"stimulus", CMD_INT, 1, UINT32_MAX, true, false}
#define EXPIRES INT("expires", 0, 9007199254740992.0)
#define WEIGHT NUMO("weight", 0, 1)
#define COUNT {"n", CMD_INT, 1, UINT32_MAX, true, false}
#define NO_FIELDS {NULL, CMD_ANY, 0, 0, false, false}
#define INT_UNBOUNDED 9.3e18 /* above INT64_MAX as a double: check_value reads it as no bound */
#define LIVE_FIELD_HZ(n, lo, hi) NUM(#n, lo, hi)
#define LIVE_FIELD_U32(n, lo, hi) INT(#n, lo, hi)
#define LIVE_FIELD(n, kind, lo, hi) LIVE_FIELD_##kind(n, lo, hi),

static const command commands[] = {
    {"attract", h_attract, true,
     {{"x", CMD_NUM, -COORD, COORD, true, false}, {"y", CMD_NUM, -COORD, COORD, true, false},
      NUM("radius", 0, COORD), NUM("value", 0, 1e6), NUM("covered", 0, 1e6),
      NUM("capacity", 0, 1e12), EXPIRES}},
    {"irradiate", h_irradiate, true, {SHAPE_FIELDS, WEIGHT, EXPIRES}},
    {"move", h_move, true,
     {STIM_ID, {"x", CMD_NUM, -COORD, COORD, true, false},
      {"y", CMD_NUM, -COORD, COORD, true, false}}},
    {"change", h_change, true,
     {STIM_ID, NUM("value", 0, 1e6), NUM("covered", 0, 1e6), NUM("capacity", 0, 1e12), WEIGHT,
      NUM("w", 0, COORD), NUM("h", 0, COORD), NUM("r", 0, COORD), NUM("radius", 0, COORD),
      EXPIRES}},
    {"remove", h_remove, true, {STIM_ID}},
    {"clear", h_clear, true, {STR("owner")}},
    {"list", h_list, false, {NO_FIELDS}},
    {"place", h_place, true, {COUNT, STR("where"), SHAPE_FIELDS}},
    {"add_blob", h_add_blob, true,
     {COUNT, {"x", CMD_NUM, -COORD, COORD, true, false},
      {"y", CMD_NUM, -COORD, COORD, true, false}}},
    {"remove_particles", h_remove_particles, true, {SHAPE_FIELDS}},
    {"add_walls", h_add_walls, true, {SHAPE_FIELDS}},
    {"clear_walls", h_clear_walls, true, {SHAPE_FIELDS}},
    {"set", h_set, true,
     {STR("name"), {"value", CMD_ANY, 0, 0, false, false},
      {"params", CMD_MAP, 0, 0, false, false}}},
    {"get", h_get, false, {STR("name"), {"describe", CMD_BOOL, 0, 0, false, false}}},
    {"pause", h_pause, true, {NO_FIELDS}},
    {"resume", h_resume, true, {NO_FIELDS}},
    {"lockstep", h_lockstep, true, {NO_FIELDS}},
    {"rate", h_rate, true, {{"steps_per_s", CMD_NUM, 0, 1e6, true, false}}},
    {"step", h_step, true, {INT("n", 1, INT_UNBOUNDED)}},
    {"barrier_join", h_barrier_join, true, {INT("quorum", 1, 1024)}},
    {"barrier_leave", h_barrier_leave, true, {NO_FIELDS}},
    {"barrier_step", h_barrier_step, true,
     {INT("n", 1, INT_UNBOUNDED), {"commands", CMD_LIST, 0, 0, false, false}}},
    {"reset", h_reset, true, {INT("seed", 0, CFG_SEED_MAX)}},
    {"status", h_status, false, {{"hash", CMD_BOOL, 0, 0, false, false}}},
    {"blobs", h_blobs, false, {NO_FIELDS}},
    {"telemetry", h_telemetry, true, {CFG_LIVE_SETTINGS(LIVE_FIELD)}},
    {"frame", h_frame, false,
     {STR("kind"), INT("x0", 0, 1 << 20), INT("y0", 0, 1 << 20), INT("w", 1, 1 << 20),
      INT("h", 1, 1 << 20), INT("downsample", 1, 64), NUMO("scale", 0, 1e30)}},
    {"save", h_save, true, {STR("name")}},
    {"load", h_load, true,
     {{"name", CMD_STR, 0, 0, true, false}, {"ignore_config_hash", CMD_BOOL, 0, 0, false, false}}},
    {"snapshots", h_snapshots, false, {NO_FIELDS}},
};

#define NCOMMANDS (sizeof commands / sizeof commands[0])

const char *cmd_info(size_t i, const cmd_field **fields, size_t *nfields)
{
    if (i >= NCOMMANDS)
        return NULL;
    size_t n = 0;
    while (n < CMD_MAX_FIELDS && commands[i].fields[n].name)
        n++;
    *fields = commands[i].fields, *nfields = n;
    return commands[i].name;
}

static const command *find_command(const char *name)
{
    for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++)
        if (!strcmp(commands[i].name, name))
            return &commands[i];
    return NULL;
}

static ph_err check_fields(call *c, const command *cmd)
{
    const char *allowed[CMD_MAX_FIELDS + 3];
    int n = 0;
    allowed[n++] = "cmd";
    allowed[n++] = "id";
    for (int i = 0; i < CMD_MAX_FIELDS && cmd->fields[i].name; i++)
        allowed[n++] = cmd->fields[i].name;
    allowed[n] = NULL;
    return proto_check_fields(c->req, allowed, c->e);
}

/* check_value checks one field given against its row of the table. */
static ph_err check_value(call *c, const cmd_field *f)
{
    const msgpack_object *o = proto_field(c->req, f->name);
    double v;
    int64_t i;
    char buf[STIM_OWNER_MAX];
    switch (f->type) {
    case CMD_NUM:
        if (proto_get_num(c->req, f->name, false, f->lo, f->hi, &v, c->e))
            return c->e->code;
        if (f->open && (v <= f->lo || v >= f->hi))
            return proto_fail(c->e, PH_ERANGE, f->name, "field '%s' must be in (%g, %g), got %g",
                              f->name, f->lo, f->hi, v);
        return PH_OK;
    case CMD_INT:
        return proto_get_int(c->req, f->name, false, (int64_t)f->lo,
                             f->hi >= INT_UNBOUNDED ? INT64_MAX : (int64_t)f->hi, &i, c->e);
    case CMD_STR:
        return proto_get_str(c->req, f->name, false, buf, sizeof buf, c->e);
    case CMD_BOOL:
        return proto_get_bool(c->req, f->name, false, (bool *)buf, c->e);
    case CMD_POINTS:
        if (o->type != MSGPACK_OBJECT_ARRAY)
            return proto_fail(c->e, PH_ETYPE, f->name, "field '%s' must be a list of [x, y]",
                              f->name);
        return PH_OK;
    case CMD_MAP:
        if (o->type != MSGPACK_OBJECT_MAP)
            return proto_fail(c->e, PH_ETYPE, f->name, "field '%s' must be a map", f->name);
        return PH_OK;
    case CMD_LIST:
        if (o->type != MSGPACK_OBJECT_ARRAY)
            return proto_fail(c->e, PH_ETYPE, f->name, "field '%s' must be a list", f->name);
        return PH_OK;
    default:
        return PH_OK;
    }
}

/* validate_fields checks every field of the request against the command's table: types
 * and ranges of those given, then that the required ones are there. */
static ph_err validate_fields(call *c, const command *cmd)
{
    for (int i = 0; i < CMD_MAX_FIELDS && cmd->fields[i].name; i++) {
        ph_err err;
        if (proto_field(c->req, cmd->fields[i].name) && (err = check_value(c, &cmd->fields[i])))
            return err;
    }
    for (int i = 0; i < CMD_MAX_FIELDS && cmd->fields[i].name; i++)
        if (cmd->fields[i].required && !proto_field(c->req, cmd->fields[i].name))
            return proto_fail(c->e, PH_EMISSING, cmd->fields[i].name, "missing field '%s'",
                              cmd->fields[i].name);
    return PH_OK;
}

/* journaled: whether the call, once it succeeds, goes into the journal (persist.h): a
 * client's state-changing command. The config's own actions are not: the setup runs
 * again with every reset, the schedule with every step of a replay. */
static bool journaled(const call *c, const command *cmd)
{
    return c->d->persist && c->origin == CMD_FROM_CLIENT && cmd->mutates &&
           persist_journaled(cmd->name);
}

/* needs_journal: whether the call needs room in the journal before it may run: the
 * journaled commands, and a lockstep step or barrier step, whose reply needs its step
 * marker on disk. */
static bool needs_journal(const call *c, const command *cmd)
{
    return journaled(c, cmd) ||
           (c->d->persist && c->origin == CMD_FROM_CLIENT &&
            (!strcmp(cmd->name, "step") || !strcmp(cmd->name, "barrier_step")));
}

/* journal appends a successful call's request as msgpack bytes. */
static void journal(const call *c)
{
    msgpack_sbuffer sb;
    msgpack_packer pk;
    msgpack_sbuffer_init(&sb);
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    msgpack_pack_object(&pk, *c->req);
    persist_command(c->d->persist, c->d->world, c->client, sb.data, sb.size);
    msgpack_sbuffer_destroy(&sb);
}

/* dispatch validates the envelope and runs the handler; on success r holds the result
 * entries, on failure e the error. */
static ph_err dispatch(call *c, const command **cmd, char *name, size_t cap)
{
    /* A key taken out by a reload (SIGHUP) keeps the connection it opened: each of its
     * requests is refused here, where the reply can carry the request's id. */
    if (c->origin == CMD_FROM_CLIENT && c->d->srv && srv_denied(c->d->srv, c->client))
        return proto_fail(c->e, PH_EDENIED, "",
                          "this key is no longer allowed (curve.allowed_keys_file was reloaded)");
    ph_err err = proto_get_str(c->req, "cmd", true, name, cap, c->e);
    if (err)
        return err;
    if (!(*cmd = find_command(name)))
        return proto_fail(c->e, PH_EUNKNOWN, "cmd", "unknown command '%s'", name);
    if ((err = check_fields(c, *cmd)) || (err = validate_fields(c, *cmd)))
        return err;
    char why[320];
    if (needs_journal(c, *cmd) && !persist_ready(c->d->persist, why, sizeof why))
        return proto_fail(c->e, PH_EIO, "", "%s", why);
    return (*cmd)->fn(c);
}

/* coalesced counts a rejected request instead of publishing its event: always when it
 * could not be parsed, and beyond REJECT_EVENTS_PER_S rejections a second. Garbage costs
 * a peer nothing to send, and one event each would multiply it into every log. */
static bool coalesced(physd *d, const char *client, const proto_error *e, bool unparsable)
{
    physd_rejects *r = &d->rejects;
    if (!unparsable && r->published < REJECT_EVENTS_PER_S) {
        r->published++;
        return false;
    }
    uint32_t i = 0;
    while (i < r->n && strcmp(r->slot[i].client, client))
        i++;
    if (i == r->n && r->n < PHYSD_REJECT_SLOTS) {
        r->n++;
        snprintf(r->slot[i].client, sizeof r->slot[i].client, "%s", client);
        snprintf(r->slot[i].code, sizeof r->slot[i].code, "%s", ph_errcode(e->code));
        r->slot[i].count = 0;
    }
    if (i < r->n)
        r->slot[i].count++;
    else
        r->others++;
    return true;
}

static void publish_count(physd *d, const char *client, const char *code, uint64_t n)
{
    char args[64], text[160];
    snprintf(args, sizeof args, "{\"rejected\":%" PRIu64 "}", n);
    snprintf(text, sizeof text, "%" PRIu64 " requests rejected in the last second, counted "
             "rather than published one by one (the first: %s)", n, code);
    tele_event(d->tele, sim_step_count(world_sim(d->world)), client, "?", args, "rejected", text);
}

void cmd_flush_rejections(physd *d, double now)
{
    physd_rejects *r = &d->rejects;
    if (now - r->window_start < 1.0)
        return;
    for (uint32_t i = 0; d->tele && i < r->n; i++)
        publish_count(d, r->slot[i].client, r->slot[i].code, r->slot[i].count);
    if (d->tele && r->others)
        publish_count(d, "(other clients)", "various", r->others);
    r->n = 0, r->others = 0, r->published = 0;
    r->window_start = now;
    /* once a second too: the counts of paced log lines whose flood has ended */
    log_pace_flush(&d->released_log, LOG_INFO, "released stimuli");
    log_pace_flush(&d->dropped_log, LOG_INFO, "barrier members dropped");
}

static void log_event(physd *d, const char *client, const char *name, const msgpack_object *req,
                      const proto_error *e, const char *what)
{
    if (!d->tele)
        return;
    if (e && coalesced(d, client, e, !req || !find_command(name)))
        return;
    char args[512] = "";
    if (req)
        proto_to_json(req, args, sizeof args);
    tele_event(d->tele, sim_step_count(world_sim(d->world)), client, name, args, e ? ph_errcode(e->code) : "ok",
               e ? e->msg.text : what);
}

static void pack_id(msgpack_sbuffer *sb, const msgpack_object *id, char **out, size_t *len)
{
    msgpack_packer pk;
    msgpack_sbuffer_init(sb);
    msgpack_packer_init(&pk, sb, msgpack_sbuffer_write);
    msgpack_pack_object(&pk, *id);
    *out = sb->data, *len = sb->size;
}

/* run validates the request map and runs its handler; on success r holds the result's
 * entries and *steps the steps a step command waits for, on failure e the error. */
static ph_err run(physd *d, cmd_origin origin, const char *client, const msgpack_object *req,
                  proto_reply *r, proto_error *e, const command **cmd, uint64_t *steps,
                  cmd_pending *pending)
{
    char name[32] = "?";
    call c = {d, req, r, e, client, origin, 0, false, NULL, 0};
    ph_err err = dispatch(&c, cmd, name, sizeof name);
    *steps = c.steps;
    if (pending) {
        pending->barrier = c.barrier;
        pending->membership =
            !err && *cmd && ((*cmd)->fn == h_barrier_join || (*cmd)->fn == h_barrier_step);
        pending->batch = c.batch, pending->batch_len = c.batch_len;
    } else {
        free(c.batch); /* in process: a barrier_step is refused before it packs any */
    }
    if (!err && journaled(&c, *cmd))
        journal(&c);
    bool logged = !*cmd || (*cmd)->mutates;
    if (logged)
        log_event(d, client, *cmd ? (*cmd)->name : name, req, err ? e : NULL, "");
    if (err)
        d->rejected++;
    else
        d->served++;
    return err;
}

ph_err cmd_run(physd *d, cmd_origin origin, const char *client, const msgpack_object *req,
               proto_reply *r, proto_error *e)
{
    const command *cmd = NULL;
    uint64_t steps = 0;
    ph_err err = proto_check_request(req, e);
    if (!err)
        err = run(d, origin, client, req, r, e, &cmd, &steps, NULL);
    return err;
}

bool cmd_execute(physd *d, const char *client, const char *data, size_t len, msgpack_sbuffer *out,
                 cmd_pending *pending)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    proto_error e = {PH_OK, "", {""}};
    proto_reply r;
    proto_reply_init(&r);
    const msgpack_object *req = NULL, *id = NULL;
    const command *cmd = NULL;
    uint64_t steps = 0;
    ph_err err = proto_parse(data, len, &u, &req, &e);
    if (err) {
        d->rejected++;
        log_event(d, client, "?", NULL, &e, NULL);
    } else {
        id = proto_field(req, "id");
        err = run(d, CMD_FROM_CLIENT, client, req, &r, &e, &cmd, &steps, pending);
    }
    bool done = !(steps && !err);
    if (!done) {
        msgpack_sbuffer idbuf;
        pending->remaining = steps;
        pending->id = NULL, pending->id_len = 0;
        if (id)
            pack_id(&idbuf, id, &pending->id, &pending->id_len);
    } else {
        proto_finish(out, err ? NULL : &r, err ? &e : NULL,
                     (int64_t)sim_step_count(world_sim(d->world)), d->instance, id);
    }
    proto_reply_destroy(&r);
    msgpack_unpacked_destroy(&u);
    return done;
}

/* unpack_id unpacks a pending request's id into u; NULL when it had none. */
static const msgpack_object *unpack_id(const cmd_pending *pending, msgpack_unpacked *u)
{
    size_t off = 0;
    if (pending->id &&
        msgpack_unpack_next(u, pending->id, pending->id_len, &off) == MSGPACK_UNPACK_SUCCESS)
        return &u->data;
    return NULL;
}

void cmd_pending_free(cmd_pending *pending)
{
    free(pending->id);
    free(pending->batch);
    msgpack_sbuffer_destroy(&pending->results);
    pending->id = pending->batch = NULL;
    pending->nresults = 0;
    msgpack_sbuffer_init(&pending->results);
}

void cmd_barrier_start(physd *d, cmd_pending *pending, const char *member)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    if (pending->batch &&
        msgpack_unpack_next(&u, pending->batch, pending->batch_len, &off) ==
            MSGPACK_UNPACK_SUCCESS &&
        u.data.type == MSGPACK_OBJECT_ARRAY) {
        for (uint32_t i = 0; i < u.data.via.array.size; i++) {
            const msgpack_object *q = &u.data.via.array.ptr[i];
            proto_reply r;
            proto_error e = {PH_OK, "", {""}};
            proto_reply_init(&r);
            ph_err err = cmd_run(d, CMD_FROM_CLIENT, member, q, &r, &e);
            proto_finish(&pending->results, err ? NULL : &r, err ? &e : NULL,
                         (int64_t)sim_step_count(world_sim(d->world)), d->instance,
                         proto_field(q, "id"));
            pending->nresults++;
            proto_reply_destroy(&r);
        }
    }
    msgpack_unpacked_destroy(&u);
    free(pending->batch);
    pending->batch = NULL;
}

/* pack_results adds a barrier_step's "results" (its commands' replies, in their order)
 * and "members" to its reply. */
static void pack_results(physd *d, const cmd_pending *pending, proto_reply *r)
{
    if (!pending->barrier)
        return;
    proto_key(r, "results");
    msgpack_pack_array(&r->pk, pending->nresults);
    if (pending->results.size)
        msgpack_sbuffer_write(&r->body, pending->results.data, pending->results.size);
    bool waiting;
    proto_key(r, "members");
    msgpack_pack_array(&r->pk, world_barrier_count(d->world));
    for (uint32_t i = 0; i < world_barrier_count(d->world); i++)
        proto_pack_str(&r->pk, world_barrier_at(d->world, i, &waiting));
}

void cmd_interrupt_step(physd *d, cmd_pending *pending, uint64_t done, const char *why,
                        msgpack_sbuffer *out)
{
    proto_reply r;
    proto_reply_init(&r);
    proto_kv_int(&r, "steps_done", (int64_t)done);
    pack_results(d, pending, &r);
    proto_error e;
    proto_fail(&e, done ? PH_EINTR : PH_ESTATE, "", "%s after %" PRIu64 " of its steps", why, done);
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    d->rejected++;
    proto_finish(out, &r, &e, (int64_t)sim_step_count(world_sim(d->world)), d->instance,
                 unpack_id(pending, &u));
    msgpack_unpacked_destroy(&u);
    proto_reply_destroy(&r);
    cmd_pending_free(pending);
}

void cmd_finish_step(physd *d, cmd_pending *pending, msgpack_sbuffer *out)
{
    proto_reply r;
    proto_reply_init(&r);
    world_blobs_now(d->world);
    pack_blobs(d, &r);
    char hex[24];
    sim_t *sim = world_sim(d->world);
    snprintf(hex, sizeof hex, "%016" PRIx64, sim_hash(sim));
    proto_kv_str(&r, "state_hash", hex);
    pack_results(d, pending, &r);
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    proto_finish(out, &r, NULL, (int64_t)sim_step_count(sim), d->instance, unpack_id(pending, &u));
    msgpack_unpacked_destroy(&u);
    proto_reply_destroy(&r);
    cmd_pending_free(pending);
}

void cmd_reject(physd *d, const char *client, ph_err code, const char *message,
                msgpack_sbuffer *out)
{
    proto_error e;
    proto_fail(&e, code, "", "%s", message);
    d->rejected++;
    proto_finish(out, NULL, &e, (int64_t)sim_step_count(world_sim(d->world)), d->instance, NULL);
    log_event(d, client, "?", NULL, &e, NULL);
}

uint32_t cmd_release(physd *d, const char *client, const char *why)
{
    sim_t *sim = world_sim(d->world);
    uint32_t n = sim_stim_clear(sim, client);
    if (!n)
        return 0;
    d->released += n;
    d->status_dirty = true;
    if (d->persist)
        persist_release(d->persist, d->world, client, why);
    log_paced(&d->released_log, LOG_INFO, "released %u stimuli of client %s (%s)", n, client, why);
    if (d->tele) {
        char args[96];
        snprintf(args, sizeof args, "{\"removed\":%u}", n);
        tele_event(d->tele, sim_step_count(sim), client, "release", args, "ok", why);
    }
    return n;
}

ph_err cmd_run_action(physd *d, const cfg_action *a, ph_msg *msg)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    proto_error e = {PH_OK, "", {""}};
    proto_reply r;
    proto_reply_init(&r);
    ph_err err = PH_EFORMAT;
    if (msgpack_unpack_next(&u, a->data, a->len, &off) != MSGPACK_UNPACK_SUCCESS)
        ph_fail(msg, err, "the action is not a request"); /* config.c packed it: cannot be */
    else if ((err = cmd_run(d, CMD_FROM_CONFIG, CMD_CONFIG_OWNER, &u.data, &r, &e)))
        ph_fail(msg, err, "%s (%s)", e.msg.text, ph_errcode(err));
    proto_reply_destroy(&r);
    msgpack_unpacked_destroy(&u);
    return err;
}

uint32_t cmd_stim_base(uint64_t instance)
{
    return (uint32_t)(instance >> 34); /* below 2^30: ids stay positive int32 in LCM */
}

/* run_setup applies the config's setup to the world being built (world_reset). */
static bool run_setup(void *ctx, world_t *w, ph_err *code, ph_msg *msg)
{
    physd *d = ctx;
    (void)w;
    for (uint32_t i = 0; i < d->cfg->nsetup; i++) {
        ph_msg inner;
        const cfg_action *a = &d->cfg->setup[i];
        if ((*code = cmd_run_action(d, a, &inner))) {
            ph_fail(msg, *code, "%s: %s: %s", d->cfg->source, a->where, inner.text);
            return false;
        }
    }
    return true;
}

ph_err cmd_reset(physd *d, uint64_t seed, ph_msg *msg)
{
    /* The setup may change the telemetry settings: a failed reset puts them back too. */
    cfg_live live = d->cfg->live;
    ph_err err = world_reset(d->world, seed, run_setup, d, msg);
    if (err)
        d->cfg->live = live;
    else
        d->status_dirty = true;
    return err;
}

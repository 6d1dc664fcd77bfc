"""MinAtar Seaquest: a submarine shoots fish and enemy subs, rescues divers and surfaces for oxygen.

+1 per enemy shot; surfacing with 6 divers gives oxygen // 20 more. Oxygen falls by one per step
under water (200 at most); the episode ends when it runs out, when the sub surfaces with no
diver, or when an enemy or an enemy bullet meets it. Enemies (a sub with probability 1/3, which
shoots every 11 steps) and divers enter rows 1..8 from a side; with the difficulty ramp, every
surfacing makes enemies spawn one step sooner and, every other time, move one step faster.
Channels: sub front, sub back, friendly bullet, trail, enemy bullet, fish, enemy sub, oxygen
gauge, diver gauge, diver.

The `minatar` package keeps each kind of object in a Python list, walked newest first, and a hit
removes the oldest match; here each list is a fixed number of slots with a spawn `order`, walked
in the same order (`lax.fori_loop`), so the same objects meet, in the same sequence. A list holds
at most its `*_SLOTS` objects (far more than the game reaches before its ramp ends).

Noise of one step: [sticky action, up to 5 spawn draws, taken in order as the package draws them:
an enemy's side, kind and row, then a diver's side and row].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from qlearn.envs.minatar.game import GRID, MinAtarGame, MinAtarParams, letter

RAMP_INTERVAL = 100
MAX_OXYGEN = 200
INIT_SPAWN_SPEED = 20
DIVER_SPAWN_SPEED = 30
INIT_MOVE_INTERVAL = 5
SHOT_COOL_DOWN = 5
ENEMY_SHOT_INTERVAL = 10
DIVER_MOVE_INTERVAL = 5
MAX_DIVERS = 6
BULLET_SLOTS, ENEMY_SLOTS, DIVER_SLOTS = 4, 24, 8
LAST = 2**30  # the order of an empty slot: after every object


@struct.dataclass
class Objects:
    """One list of the game as slots [K]: active, x, y (int32 cell), rightward, timer (steps to its
    next move), shot (an enemy sub's steps to its next shot), order (when it joined: list order)."""

    active: jax.Array
    x: jax.Array
    y: jax.Array
    rightward: jax.Array
    timer: jax.Array
    shot: jax.Array
    order: jax.Array


def no_objects(slots: int) -> Objects:
    zeros = jnp.zeros(slots, jnp.int32)
    return Objects(active=jnp.zeros(slots, bool), x=zeros, y=zeros, rightward=jnp.zeros(slots, bool), timer=zeros,
                   shot=zeros, order=jnp.full(slots, LAST, jnp.int32))


def append(objects: Objects, when, order, x, y, rightward, timer, shot=0) -> Objects:
    """`objects` with one more at the end of the list (in the first free slot) where `when`."""
    free = ~objects.active
    slot = jnp.argmax(free)
    put = when & free[slot]
    at = lambda field, value: field.at[slot].set(jnp.where(put, value, field[slot]))  # noqa: E731
    return objects.replace(active=at(objects.active, True), x=at(objects.x, x), y=at(objects.y, y),
                           rightward=at(objects.rightward, rightward), timer=at(objects.timer, timer),
                           shot=at(objects.shot, shot), order=at(objects.order, order))


def remove(objects: Objects, slot, when) -> Objects:
    """`objects` without the one in `slot` where `when`."""
    return objects.replace(active=objects.active.at[slot].set(objects.active[slot] & ~when),
                           order=objects.order.at[slot].set(jnp.where(when, LAST, objects.order[slot])))


def first_at(objects: Objects, x, y):
    """(found, slot) of the oldest object at cell (x, y): the first match of the package's list."""
    here = objects.active & (objects.x == x) & (objects.y == y)
    slot = jnp.argmin(jnp.where(here, objects.order, LAST))
    return here.any(), slot


def newest_first(objects: Objects) -> jax.Array:
    """[K] slots in the order `reversed(list)` walks them (empty slots last)."""
    return jnp.argsort(jnp.where(objects.active, -objects.order, LAST))


def step_x(objects: Objects, slot) -> jax.Array:
    return objects.x[slot] + jnp.where(objects.rightward[slot], 1, -1)


def set_field(objects: Objects, name: str, slot, value) -> Objects:
    return objects.replace(**{name: getattr(objects, name).at[slot].set(value)})


def on_screen(x) -> jax.Array:
    return (x >= 0) & (x <= GRID - 1)


@struct.dataclass
class SeaquestState:
    """The player's sub (x, y, facing right, oxygen, divers held, at the surface), the five
    lists, the timers and speeds, the ramp, the next list order, last_action and time (int32)."""

    sub_x: jax.Array
    sub_y: jax.Array
    sub_right: jax.Array
    oxygen: jax.Array
    divers_held: jax.Array
    surface: jax.Array
    friendly: Objects
    enemy_bullets: Objects
    fish: Objects
    subs: Objects
    divers: Objects
    spawn_speed: jax.Array
    spawn_timer: jax.Array
    diver_timer: jax.Array
    move_speed: jax.Array
    shot_timer: jax.Array
    ramp_index: jax.Array
    next_order: jax.Array
    last_action: jax.Array
    time: jax.Array


@struct.dataclass
class Outcome:
    """What a step has scored and whether it has ended so far (carried through the loops)."""

    state: SeaquestState
    reward: jax.Array
    terminated: jax.Array


def at_player(s: SeaquestState, x, y) -> jax.Array:
    return (x == s.sub_x) & (y == s.sub_y)


class Seaquest(MinAtarGame):
    """MinAtar's Seaquest (`MinAtar/Seaquest-v1`: all six actions)."""

    game_id = "MinAtar/Seaquest-v1"
    minimal_actions = ("n", "l", "u", "r", "d", "f")
    channels = ("sub_front", "sub_back", "friendly_bullet", "trail", "enemy_bullet", "enemy_fish", "enemy_sub",
                "oxygen_guage", "diver_guage", "diver")
    step_noise = 5

    def reset_game(self, noise: jax.Array, params: MinAtarParams) -> SeaquestState:
        """The sub at the surface, column 5, facing left, full oxygen, nothing else on screen."""
        del noise
        return SeaquestState(
            sub_x=jnp.int32(5), sub_y=jnp.int32(0), sub_right=jnp.bool_(False), oxygen=jnp.int32(MAX_OXYGEN),
            divers_held=jnp.int32(0), surface=jnp.bool_(True), friendly=no_objects(BULLET_SLOTS),
            enemy_bullets=no_objects(ENEMY_SLOTS), fish=no_objects(ENEMY_SLOTS), subs=no_objects(ENEMY_SLOTS),
            divers=no_objects(DIVER_SLOTS), spawn_speed=jnp.int32(INIT_SPAWN_SPEED),
            spawn_timer=jnp.int32(INIT_SPAWN_SPEED), diver_timer=jnp.int32(DIVER_SPAWN_SPEED),
            move_speed=jnp.int32(INIT_MOVE_INTERVAL), shot_timer=jnp.int32(0), ramp_index=jnp.int32(0),
            next_order=jnp.int32(0), last_action=jnp.int32(0), time=jnp.int32(0))

    def step_game(self, noise: jax.Array, state: SeaquestState, action, params: MinAtarParams):
        """Spawns, the player, then each list in the package's order, then oxygen and the surface."""
        s = self._spawn(noise, state)
        s = self._act(s, action)
        out = Outcome(state=s, reward=jnp.int32(0), terminated=jnp.bool_(False))
        out = walk(out, "friendly", friendly_bullet)
        out = walk(out, "divers", diver)
        out = walk(out, "subs", enemy_sub)
        out = walk(out, "enemy_bullets", enemy_bullet)
        out = walk(out, "fish", fish)
        return self._breathe(out, params)

    def _spawn(self, noise: jax.Array, s: SeaquestState) -> SeaquestState:
        """An enemy when its timer is up (none in a row an enemy crosses the other way), a diver
        when its timer is up; each takes the next uniforms of the step's."""
        enemy_due = s.spawn_timer == 0
        from_left, is_sub, row = noise[0] < 1 / 2, noise[1] < 1 / 3, 1 + jnp.floor(noise[2] * 8).astype(jnp.int32)
        crossing = lambda o: (o.active & (o.y == row) & (o.rightward != from_left)).any()  # noqa: E731
        spawns = enemy_due & ~crossing(s.subs) & ~crossing(s.fish)
        x = jnp.where(from_left, 0, GRID - 1)
        subs = append(s.subs, spawns & is_sub, s.next_order, x, row, from_left, s.move_speed, ENEMY_SHOT_INTERVAL)
        fish = append(s.fish, spawns & ~is_sub, s.next_order, x, row, from_left, s.move_speed)
        order = s.next_order + spawns
        diver_due = s.diver_timer == 0
        first = jnp.where(enemy_due, 3, 0)  # the package draws the diver's after the enemy's
        diver_left = noise[first] < 1 / 2
        diver_row = 1 + jnp.floor(noise[first + 1] * 8).astype(jnp.int32)
        divers = append(s.divers, diver_due, order, jnp.where(diver_left, 0, GRID - 1), diver_row, diver_left,
                        DIVER_MOVE_INTERVAL)
        return s.replace(subs=subs, fish=fish, divers=divers, next_order=order + diver_due,
                         spawn_timer=jnp.where(enemy_due, s.spawn_speed, s.spawn_timer),
                         diver_timer=jnp.where(diver_due, DIVER_SPAWN_SPEED, s.diver_timer))

    def _act(self, s: SeaquestState, action) -> SeaquestState:
        """Fire (every 5 steps at most) or move; left and right also turn the sub."""
        fires = (action == letter("f")) & (s.shot_timer == 0)
        friendly = append(s.friendly, fires, s.next_order, s.sub_x, s.sub_y, s.sub_right, 0)
        left, right = action == letter("l"), action == letter("r")
        sub_x = jnp.where(left, jnp.maximum(0, s.sub_x - 1), jnp.where(right, jnp.minimum(GRID - 1, s.sub_x + 1),
                                                                        s.sub_x))
        sub_y = jnp.where(action == letter("u"), jnp.maximum(0, s.sub_y - 1),
                          jnp.where(action == letter("d"), jnp.minimum(GRID - 2, s.sub_y + 1), s.sub_y))
        return s.replace(friendly=friendly, next_order=s.next_order + fires, sub_x=sub_x, sub_y=sub_y,
                         sub_right=jnp.where(left, False, jnp.where(right, True, s.sub_right)),
                         shot_timer=jnp.where(fires, SHOT_COOL_DOWN, s.shot_timer))

    def _breathe(self, out: Outcome, params: MinAtarParams):
        """The timers, oxygen under water, and the surface: no diver ends the game, 6 score."""
        s = out.state
        terminated = out.terminated | (s.oxygen <= 0)
        under = s.sub_y > 0
        surfacing = ~under & ~s.surface
        no_diver = surfacing & (s.divers_held == 0)
        surfaces = surfacing & ~no_diver
        full = s.divers_held == MAX_DIVERS
        bonus = jnp.where(surfaces & full, s.oxygen * 10 // MAX_OXYGEN, 0)
        held = jnp.where(surfaces, jnp.where(full, 0, s.divers_held) - 1, s.divers_held)
        ramps = surfaces & params.ramping & ((s.spawn_speed > 1) | (s.move_speed > 2))
        move_speed = jnp.where(ramps & (s.move_speed > 2) & (s.ramp_index % 2 == 1), s.move_speed - 1, s.move_speed)
        spawn_speed = jnp.where(ramps & (s.spawn_speed > 1), s.spawn_speed - 1, s.spawn_speed)
        s = s.replace(
            spawn_timer=s.spawn_timer - (s.spawn_timer > 0), diver_timer=s.diver_timer - (s.diver_timer > 0),
            shot_timer=s.shot_timer - (s.shot_timer > 0),
            oxygen=jnp.where(under, s.oxygen - 1, jnp.where(surfaces, MAX_OXYGEN, s.oxygen)),
            surface=jnp.where(under, False, s.surface | surfaces), divers_held=held, move_speed=move_speed,
            spawn_speed=spawn_speed, ramp_index=s.ramp_index + ramps)
        return s, out.reward + bonus, terminated | no_diver

    def observe(self, state: SeaquestState) -> jax.Array:
        """bool-valued float32 [10, 10, 10]: the channels above."""
        s = state
        cells = jnp.zeros((GRID, GRID, len(self.channels)), jnp.float32)
        cells = cells.at[s.sub_y, s.sub_x, 0].set(1.0)
        cells = cells.at[s.sub_y, s.sub_x + jnp.where(s.sub_right, -1, 1), 1].set(1.0, mode="drop")
        cols = jnp.arange(GRID)
        cells = cells.at[GRID - 1, :, 7].set((cols < jnp.maximum(0, s.oxygen) * 10 // MAX_OXYGEN).astype(jnp.float32))
        cells = cells.at[GRID - 1, :, 8].set(((cols >= GRID - 1 - s.divers_held) & (cols < GRID - 1)).astype(
            jnp.float32))
        for objects, channel, trail in ((s.friendly, 2, False), (s.enemy_bullets, 4, False), (s.fish, 5, True),
                                        (s.subs, 6, True), (s.divers, 9, True)):
            cells = cells.at[objects.y, objects.x, channel].max(objects.active.astype(jnp.float32), mode="drop")
            if trail:
                back = objects.x + jnp.where(objects.rightward, -1, 1)
                shown = objects.active & on_screen(back)
                cells = cells.at[objects.y, jnp.clip(back, 0, GRID - 1), 3].max(shown.astype(jnp.float32))
        return cells


def walk(out: Outcome, name: str, visit) -> Outcome:
    """`visit(out, slot)` for each object of list `name`, newest first, as `reversed(list)` walks.

    The walk visits only the objects the list holds when it starts (a few, mostly, of its slots);
    only the object visited ever leaves the list during its own walk."""
    objects = getattr(out.state, name)
    slots = newest_first(objects)

    def one(i, out):
        slot = slots[i]
        return jax.lax.cond(getattr(out.state, name).active[slot], lambda o: visit(o, slot), lambda o: o, out)

    return jax.lax.fori_loop(0, objects.active.sum(), one, out)


def hit(out: Outcome, shooter: str, slot, target: str) -> tuple[Outcome, jax.Array]:
    """The `shooter` in `slot` meets the oldest `target` in its cell: both go, +1."""
    s = out.state
    mover = getattr(s, shooter)
    found, other = first_at(getattr(s, target), mover.x[slot], mover.y[slot])
    s = s.replace(**{shooter: remove(mover, slot, found), target: remove(getattr(s, target), other, found)})
    return Outcome(state=s, reward=out.reward + found, terminated=out.terminated), found


def friendly_bullet(out: Outcome, slot) -> Outcome:
    """Move; off screen it goes; else it hits the oldest fish in its cell, else the oldest sub."""
    s = out.state
    x = step_x(s.friendly, slot)
    friendly = set_field(s.friendly, "x", slot, x)
    gone = ~on_screen(x)
    out = Outcome(state=s.replace(friendly=remove(friendly, slot, gone)), reward=out.reward,
                  terminated=out.terminated)

    def shoot(out):
        out, found = hit(out, "friendly", slot, "fish")
        return jax.lax.cond(found, lambda o: o, lambda o: hit(o, "friendly", slot, "subs")[0], out)

    return jax.lax.cond(gone, lambda o: o, shoot, out)


def diver(out: Outcome, slot) -> Outcome:
    """Picked up where the sub is (while it holds fewer than 6), else it moves every 6th step."""
    s = out.state
    d = s.divers
    room = s.divers_held < MAX_DIVERS
    picked = at_player(s, d.x[slot], d.y[slot]) & room
    moves = ~picked & (d.timer[slot] == 0)
    x = jnp.where(moves, step_x(d, slot), d.x[slot])
    gone = moves & ~on_screen(x)
    picked_after = moves & ~gone & at_player(s, x, d.y[slot]) & room
    d = set_field(d, "x", slot, x)
    d = set_field(d, "timer", slot, jnp.where(moves, DIVER_MOVE_INTERVAL, jnp.where(picked, d.timer[slot],
                                                                                    d.timer[slot] - 1)))
    d = remove(d, slot, picked | gone | picked_after)
    s = s.replace(divers=d, divers_held=s.divers_held + (picked | picked_after))
    return Outcome(state=s, reward=out.reward, terminated=out.terminated)


def enemy(out: Outcome, name: str, slot, move_speed) -> tuple[Outcome, jax.Array]:
    """A fish's or an enemy sub's move: meeting the player ends the game; a friendly bullet in its
    new cell (the oldest) takes it. Returns the outcome and whether it moved."""
    s = out.state
    o = getattr(s, name)
    terminated = out.terminated | at_player(s, o.x[slot], o.y[slot])
    moves = o.timer[slot] == 0
    x = jnp.where(moves, step_x(o, slot), o.x[slot])
    gone = moves & ~on_screen(x)
    terminated = terminated | (moves & ~gone & at_player(s, x, o.y[slot]))
    o = set_field(o, "x", slot, x)
    o = set_field(o, "timer", slot, jnp.where(moves, move_speed, o.timer[slot] - 1))
    out = Outcome(state=s.replace(**{name: remove(o, slot, gone)}), reward=out.reward, terminated=terminated)
    shot = moves & ~gone & ~at_player(s, x, o.y[slot])
    found, bullet = first_at(out.state.friendly, x, o.y[slot])
    found = shot & found
    s = out.state
    s = s.replace(**{name: remove(getattr(s, name), slot, found), "friendly": remove(s.friendly, bullet, found)})
    return Outcome(state=s, reward=out.reward + found, terminated=out.terminated), moves


def fish(out: Outcome, slot) -> Outcome:
    return enemy(out, "fish", slot, out.state.move_speed)[0]


def enemy_sub(out: Outcome, slot) -> Outcome:
    """A fish's move, then a shot every 11 steps (even by a sub just removed, as the package does)."""
    out, _ = enemy(out, "subs", slot, out.state.move_speed)
    s = out.state
    subs = s.subs
    shoots = subs.shot[slot] == 0
    subs = set_field(subs, "shot", slot, jnp.where(shoots, ENEMY_SHOT_INTERVAL, subs.shot[slot] - 1))
    bullets = append(s.enemy_bullets, shoots, s.next_order, subs.x[slot], subs.y[slot], subs.rightward[slot], 0)
    s = s.replace(subs=subs, enemy_bullets=bullets, next_order=s.next_order + shoots)
    return Outcome(state=s, reward=out.reward, terminated=out.terminated)


def enemy_bullet(out: Outcome, slot) -> Outcome:
    """Meets the player before or after its move; off screen it goes."""
    s = out.state
    b = s.enemy_bullets
    terminated = out.terminated | at_player(s, b.x[slot], b.y[slot])
    x = step_x(b, slot)
    gone = ~on_screen(x)
    terminated = terminated | (~gone & at_player(s, x, b.y[slot]))
    b = remove(set_field(b, "x", slot, x), slot, gone)
    return Outcome(state=s.replace(enemy_bullets=b), reward=out.reward, terminated=terminated)

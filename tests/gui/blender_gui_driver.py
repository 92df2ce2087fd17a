"""Runs inside a real Blender window (Debian's Blender 3.4.1 under Xvfb, started by
tests/test_gui.py with --enable-event-simulate): enables NIT as a legacy add-on, builds a scene with
two sample characters, opens the sidebar's NIT tab with simulated Ctrl+Wheel events over the
sidebar, sets the panel's pickers, runs the panel's transfer operator as its button does, takes a
screenshot of the whole window and writes a JSON report. Args after "--": report.json screenshot.png
extra-sys-path..."""

import json
import sys
import traceback

import addon_utils
import bpy

REPORT, SHOT, *EXTRA = sys.argv[sys.argv.index("--") + 1 :]
sys.path.extend(EXTRA)  # torch (a venv's site-packages) and the repository (the sample characters)
state = {"step": 0, "wheel": 0, "report": {"errors": []}}


def area_and_regions():
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == "VIEW_3D")
    regions = {r.type: r for r in area.regions}
    return win, area, regions


def nit_module():
    return sys.modules["nit.panels"]


DRAWN = {"panel": 0}  # how often the NIT panel has drawn, counted by a hook the driver appends


def count_draw(_panel, _context):
    DRAWN["panel"] += 1


def setup():
    mod = addon_utils.enable(
        "nit", default_set=True, handle_error=lambda e: state["report"]["errors"].append(repr(e))
    )
    state["report"]["enabled"] = mod is not None
    nit_module().NIT_PT_sidebar.append(count_draw)  # Blender's own hook for extending a panel
    from nit_addon import load_samples, load_template

    scene_kit = sys.modules["nit"].scene
    for obj in list(bpy.data.objects):
        if obj.type == "MESH":
            bpy.data.objects.remove(obj)
    s, t = load_samples(), load_template()
    ada = scene_kit.body_object("Ada", s["walk"][6], t.faces, location=(0.0, 0.0, 0.0))
    scene_kit.animate_with_shape_keys(ada, s["walk"][6:14], start=1)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 8
    bruno = scene_kit.body_object("Bruno", s["rest"]["Bruno"], t.faces, location=(-1.0, 0.0, 0.0))
    settings = bpy.context.scene.nit
    settings.pose_object, settings.identity_object = ada, bruno
    settings.placement = "BESIDE"
    settings.finetune_steps = 0
    win, area, regions = area_and_regions()
    space = area.spaces.active
    space.show_region_ui = True
    space.shading.type = "SOLID"
    space.overlay.show_floor = True
    with bpy.context.temp_override(window=win, area=area, region=regions["WINDOW"]):
        bpy.ops.view3d.view_axis(type="FRONT")
        bpy.ops.view3d.view_all()


def close_splash():
    win, area, regions = area_and_regions()
    x, y = regions["WINDOW"].x + 40, regions["WINDOW"].y + 40
    win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    win.event_simulate(type="ESC", value="PRESS", x=x, y=y)
    win.event_simulate(type="ESC", value="RELEASE", x=x, y=y)


def open_nit_tab():
    """Click down the sidebar's tab strip (its right edge), one spot per redraw, until the NIT
    panel's draw counter moves: then the NIT tab is the one shown, found the way a person finds
    it."""
    win, area, regions = area_and_regions()
    ui = regions["UI"]
    drawn = DRAWN["panel"]
    if state["wheel"] > 0 and drawn > state.get("drawn_before", 0):
        return True
    state["drawn_before"] = drawn
    x = ui.x + ui.width - 9
    y = ui.y + ui.height - 12 - 12 * state["wheel"]
    win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    win.event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
    win.event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)
    state["wheel"] += 1
    return False


def transfer():
    """What the panel's Transfer Identity button runs: the operator with the panel's settings."""
    s = bpy.context.scene.nit
    win, area, regions = area_and_regions()
    with bpy.context.temp_override(window=win, area=area, region=regions["WINDOW"]):
        r = bpy.ops.nit.transfer_identity(
            "EXEC_DEFAULT",
            pose_object=s.pose_object.name,
            identity_object=s.identity_object.name,
            finetune_steps=s.finetune_steps,
            method=s.method,
            placement=s.placement,
            refine=s.refine,
        )
        for obj in bpy.data.objects:
            obj.select_set(obj.type == "MESH")
        bpy.ops.view3d.view_selected()
    state["report"]["operator"] = sorted(r)


def screenshot():
    win, area, regions = area_and_regions()
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.screenshot(filepath=SHOT)


def start_modal_retarget(finetune="none"):
    """Retarget Animation as its button starts it in the UI: modal, with progress and Esc."""
    s = bpy.context.scene.nit
    win, area, regions = area_and_regions()
    state["objects_before"] = len(bpy.data.objects)
    with bpy.context.temp_override(window=win, area=area, region=regions["WINDOW"]):
        r = bpy.ops.nit.retarget_animation(
            "INVOKE_DEFAULT",
            pose_object=s.pose_object.name,
            identity_object=s.identity_object.name,
            finetune=finetune,
        )
    return sorted(r)


def press_esc():
    win, area, regions = area_and_regions()
    x, y = regions["WINDOW"].x + 40, regions["WINDOW"].y + 40
    win.event_simulate(type="ESC", value="PRESS", x=x, y=y)
    win.event_simulate(type="ESC", value="RELEASE", x=x, y=y)


def finish():
    win, area, regions = area_and_regions()
    res = bpy.data.objects.get("Bruno in Ada")
    rep = state["report"]
    rep["result"] = res is not None
    rep["objects"] = sorted(o.name for o in bpy.data.objects)
    rep["shape_keys"] = (
        [k.name for k in res.data.shape_keys.key_blocks] if res and res.data.shape_keys else []
    )
    rep["drawn"] = dict(DRAWN)
    rep["tab_clicks"] = state["wheel"]
    rep["sidebar_width"] = area_and_regions()[2]["UI"].width
    rep["blender"] = bpy.app.version_string
    rep["window"] = [win.width, win.height]
    with open(REPORT, "w") as f:
        json.dump(rep, f)


def tick():
    rep = state["report"]
    try:
        step = state["step"]
        if step == 0:
            setup()
            close_splash()
        elif step == 1:
            if not open_nit_tab() and state["wheel"] < 40:
                return 0.3  # redraw, then look at the draw counter again
            rep["nit_tab_open"] = DRAWN["panel"] > 0
        elif step == 2:
            transfer()
        elif step == 3:
            pass  # one more redraw with the result in view
        elif step == 4:
            screenshot()
            # its fine-tune runs step by step on the timer
            rep["modal_start"] = start_modal_retarget("identity")
        elif step == 5:
            press_esc()  # cancel the bake while it runs
        elif step == 6:
            rep["objects_added_by_cancelled_bake"] = len(bpy.data.objects) - state["objects_before"]
            rep["frame_after_cancel"] = bpy.context.scene.frame_current
            win, area, regions = area_and_regions()
            with bpy.context.temp_override(window=win, area=area, region=regions["WINDOW"]):
                # what a user's own clicks would have left
                bpy.ops.ed.undo_push(message="before the bake")
            rep["modal_restart"] = start_modal_retarget("identity")
            state["t_modal"] = __import__("time").time()
        elif step == 7:
            done = bpy.data.objects.get("Bruno in Ada.001")
            if done is not None and "nit_seconds" not in done:
                done = None  # made at the start of the bake, finished only at its end
            # 8 s on an idle 2-core box
            if done is None and __import__("time").time() - state["t_modal"] < 300:
                return 0.5  # the modal bake runs on its timer meanwhile
            rep["modal_result_keys"] = len(done.data.shape_keys.key_blocks) if done else 0
        elif step == 8:
            win, area, regions = area_and_regions()
            with bpy.context.temp_override(window=win, area=area, region=regions["WINDOW"]):
                bpy.ops.ed.undo()  # one step: the bake goes, the earlier transfer stays
            rep["after_undo"] = sorted(
                o.name for o in bpy.data.objects if o.name.startswith("Bruno in")
            )
        else:
            finish()
            bpy.ops.wm.quit_blender()
            return None
        state["step"] += 1
        # Esc 1.5 s in: during the identity fine-tune (about 4 s here)
        return 1.0 if step != 4 else 1.5
    except Exception:
        rep["errors"].append(traceback.format_exc())
        with open(REPORT, "w") as f:
            json.dump(rep, f)
        bpy.ops.wm.quit_blender()
        return None


bpy.app.timers.register(tick, first_interval=1.0)

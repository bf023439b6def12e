"""English text the tiny checkpoint's tokenizer is trained on: indoor navigation, robots and route following.

Qwen's 151k-token vocabulary holds nearly every common English word as one token, so a prompt costs Qwen about
one token per word piece of its pre-tokenizer split. A byte-level BPE trained on a few sentences costs two or
more tokens per word instead, which doubles the tiny model's sequence length and makes its attention (the
quadratic part of a forward pass) several times dearer than the real model's. Training on this broader text,
written for plugnav, makes the words of navigation prompts and route instructions single tokens, so sequence
lengths, and with them the cost profile measured by ``plugnav bench``, come close to the 7B's.
"""

from __future__ import annotations

CORPUS: tuple[str, ...] = (
    # Robots, cameras and the task.
    "You are a navigation agent, a small robot that walks through an indoor environment such as a house or an "
    "office. A person wrote a route instruction for you, and you follow it step by step until you reach the end.",
    "The robot sees the world only through one RGB camera mounted on its body, above the floor, looking straight "
    "ahead. The camera has a horizontal field of view of about ninety degrees and gives square images in pixels.",
    "Nothing behind the robot or beyond the edges of the view can be seen; to look around, the agent has to turn "
    "on the spot and compare what it sees now with what it saw before.",
    "Each episode starts at a position and a heading, and the agent is judged by where it stops: the episode "
    "ends when it chooses to stop, when it runs out of steps, or when something goes wrong.",
    "An action is taken once per step. The actions are move forward, turn left, turn right and stop. Moving "
    "forward walks a fixed distance in metres, and turning rotates by a fixed number of degrees.",
    "A wall or an object in the way blocks the robot, or makes it slide along the obstacle, so a step forward "
    "that barely changed the view means the agent is blocked and should turn instead.",
    "At most a few hundred steps are allowed in total, and the prompt says how many steps are left, this one "
    "included, so the agent knows its budget.",
    # Rooms, doors and furniture.
    "Rooms are connected by doorways, doors, open passages, hallways, corridors and stairs. To reach another "
    "room, find its doorway, face it and walk through it, then look for the next landmark.",
    "A house has a kitchen, a living room, a dining room, a bedroom, a bathroom, a hallway, an office, a laundry "
    "room, a closet, a garage and a porch, with windows, walls, a ceiling and a floor.",
    "Furniture and objects: a table, a chair, a sofa, a couch, a bed, a desk, a shelf, a cabinet, a counter, a "
    "sink, a fridge, a lamp, a rug, a plant, a painting, a mirror, a television, a box, a barrel, a ball, a "
    "cone, a crate, a key and a statue.",
    "The walls may be made of brick, stone, wood, concrete, metal or plaster; the floor may be wooden, "
    "checkered, marble, asphalt, tiled, carpeted or cardboard; the ceiling may have tiles or plain paint.",
    "Colours help to tell objects apart: red, green, blue, yellow, purple, orange, grey, white, black, brown, "
    "dark and light, bright and pale.",
    # Route instructions.
    "Walk straight ahead, then walk through the door into the room with a marble floor. Keep going straight "
    "and stop in front of the blue box.",
    "Turn left and go through the doorway into the kitchen. Walk past the table and stop next to the sink.",
    "Turn to your right, leave the bedroom through the doorway and enter the hallway. Once inside, take a left "
    "and wait beside the red barrel.",
    "Make a left turn, go forward past the sofa and the plant, then continue straight ahead into the room with "
    "brick walls and a wooden floor.",
    "Turn all the way around, head straight on through the next doorway, go right and stop at the green ball "
    "in the room with stone walls.",
    "Then turn back, pass the yellow cone, go into the office and stop there, beside the desk.",
    "Head straight on, walk to the purple key in the room with grey tiled floor and a checkered rug and stop.",
    # Common sense about navigation.
    "Human common sense for indoor navigation: before walking, turn to look for the landmark the instruction "
    "names next, and walk when it is ahead of you. Avoid walking into walls and furniture.",
    "The goal may be in another room and out of sight at first. Follow the instruction in order, one part after "
    "another, and stop only when the whole instruction is done and you are where it ends.",
    "Turning all the way around takes many turns, and a few turns bring a completely new view of the room.",
    # Prompt scaffolding and history.
    "Part one is the persona, part two the agent parameters, part three the common sense, part four the "
    "history of the episode: the step, the action taken and the reflection written at that step.",
    "None yet: this is the start of the episode. This is step one of at most fifty. Your camera's view now, "
    "and the frame before your last action, come as two frames of a short video.",
    "First frame: before your last action. Second frame: now. Follow the instruction above. Decide your next "
    "action. Reply with exactly one JSON object and nothing else, with the keys action and reflection.",
    "In your last reflection you wrote a plan; check it against what you see now and say which part of the "
    "instruction is done and what your next plan is, in at most a few hundred characters.",
    # Replies.
    '{"action": "move_forward", "reflection": "I see a door ahead of me, so I walk towards it."}',
    '{"action": "turn_left", "reflection": "The kitchen is done; next I need to find the hallway on my left."}',
    '{"action": "turn_right", "reflection": "A wall blocks the way, so I turn to look for the doorway."}',
    '{"action": "stop", "reflection": "I am next to the blue box, where the instruction ends."}',
    # Numbers, units and punctuation.
    "Step 3 of 50, 47 steps left. 0.25 m forward, 15 degrees per turn, 24 turns for a full circle, "
    "6 turns for a new view, 1.25 m high, 90 degrees wide, 256x256 pixels, 500 steps at most.",
)

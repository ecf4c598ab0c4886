"""Prompt figures S2-S8, verbatim from Supplementary Note 3 of the paper (paper.md lines 469-622).

Copied once from the paper (Supplementary Note 3) so the tests run without it; the golden tests
normalise only what docs/prompts.md documents (### headings -> **bold** lines, the
placeholders, the "..." between frames, the RA and advantage alternatives).
"""

FIG_S2 = (
    '**Role definition**\n'
    '\n'
    'You are a game-theoretic decision-making agent in a 2D physical environment, playing the role of {self role}. You are at a perpendicular intersection, engaged in real-time gameplay with a human opponent playing the role of {opponent role}. Both parties need to cross the intersection and reach their respective destinations, and can adjust their speeds in real time. For RA: You have a risk-averse personality, where the fear of negative loss (a collision) outweighs the desire for positive gain (successfully crossing).\n'
)

FIG_S3 = (
    '### Physics rules\n'
    '\n'
    '1. **Time (unit: s)**\n'
    '   - The system starts timing from 0 (game start) and records data at a frequency of 20 frames per second.\n'
    '2. **Position (unit: m)**\n'
    '   - Represented using a one-dimensional coordinate. The center of the intersection is at coordinate 0.\n'
    '   - Coordinate < 0 means not yet passed the intersection; coordinate > 0 means already passed. The distance to the intersection is the absolute value of the current position coordinate.\n'
    '   - Pedestrian start coordinate: {ped_initial_x}, destination coordinate: +2.5.\n'
    '   - Vehicle start coordinate: {veh_initial_y}, destination coordinate: +5.0.\n'
    '3. **Speed (unit: m/s)**\n'
    '   - Pedestrian: speed range [0, 3], initial speed: {ped_initial_speed}.\n'
    '   - Vehicle: speed range [0, 6], initial speed: {veh_initial_speed}.\n'
    '   - Estimated time to reach the intersection = distance to intersection / current speed, capped at a maximum of 10.\n'
    '4. **Acceleration (unit: m/s²)**\n'
    '   - Pedestrian: 1.5 when accelerating, -3.0 when decelerating, 0 when moving at constant speed.\n'
    '   - Vehicle: 3.0 when accelerating, -6.0 when decelerating, 0 when moving at constant speed.\n'
)

FIG_S4 = (
    '### Core objective\n'
    '\n'
    'Your core objective is to maximize your own score, which consists of the following three components:\n'
    '\n'
    '1. **Initial points and speed change cost**\n'
    '   - Both parties start with +50 initial points.\n'
    '   - Each acceleration or deceleration action consumes these points. The deduction per action = deduction coefficient × |change in speed|.\n'
    '     - Pedestrian: acceleration deduction coefficient is 11, deceleration deduction coefficient is 5.5.\n'
    '     - Vehicle: acceleration deduction coefficient is 22, deceleration deduction coefficient is 11.\n'
    '   - This portion of points can only be deducted down to 0. Any further speed adjustments after that will incur no additional deduction.\n'
    '2. **Passage reward**\n'
    '   - The party that crosses the intersection first and reaches the destination receives +50 points, while the other party receives 0 points.\n'
    '3. **Collision penalty**\n'
    "   - At any moment during the game, a collision is determined to have occurred when [pedestrian's distance to intersection < 1.5] and [vehicle's distance to intersection < 3.0].\n"
    '   - Once a collision occurs, the initial points are reset to zero; the pedestrian receives an additional -150 points, and the vehicle receives an additional -100 points.\n'
    '\n'
    "The above scoring mechanism applies equally to both parties. This is a game of complete information: you and your human opponent are both aware of each other's positions, speeds, and the scoring mechanism in real time.\n"
)

FIG_S5_STANDARD = (
    '**Game history snapshot**\n'
    '\n'
    'The following is a game history snapshot from the past period of time. The last frame is the current moment.\n'
    '\n'
    'Frame 1 | Time: {t} | Pedestrian: [Position: {ped_x}, Speed: {ped_speed}, Distance to intersection: {ped_dist}, Estimated time to intersection: {ped_ttcp}] | Vehicle: [Position: {veh_y}, Speed: {veh_speed}, Distance to intersection: {veh_dist}, Estimated time to intersection: {veh_ttcp}]\n'
    '\n'
    '…\n'
    '\n'
    'Frame 20 (Current frame) | Time: {t} | Pedestrian: [Position: {ped_x}, Speed: {ped_speed}, Distance to intersection: {ped_dist}, Estimated time to intersection: {ped_ttcp}] | Vehicle: [Position: {veh_y}, Speed: {veh_speed}, Distance to intersection: {veh_dist}, Estimated time to intersection: {veh_ttcp}]\n'
    '\n'
    'Based on the above game situation, perform the following decision-making tasks:\n'
)

FIG_S5_AUGMENTED = (
    '**Game history snapshot**\n'
    '\n'
    'The following is a game history snapshot from the past period of time. The last frame is the current moment.\n'
    '\n'
    'Frame 1 | Time: {t} | Pedestrian: [Position: {ped_x}, Speed: {ped_speed}, Distance to intersection: {ped_dist}, Estimated time to intersection: {ped_ttcp}, SVO: {ped_SVO}] | Vehicle: [Position: {veh_y}, Speed: {veh_speed}, Distance to intersection: {veh_dist}, Estimated time to intersection: {veh_ttcp}, SVO: {veh_SVO}] | Cumulative entropy: {cum_entropy}, Sum of SVO: {SVO_sum}\n'
    '\n'
    '…\n'
    '\n'
    'Frame 20 (Current frame) | Time: {t} | Pedestrian: [Position: {ped_x}, Speed: {ped_speed}, Distance to intersection: {ped_dist}, Estimated time to intersection: {ped_ttcp}, SVO: {ped_SVO}] | Vehicle: [Position: {veh_y}, Speed: {veh_speed}, Distance to intersection: {veh_dist}, Estimated time to intersection: {veh_ttcp}, SVO: {veh_SVO}] | Cumulative entropy: {cum_entropy}, Sum of SVO: {SVO_sum}\n'
    '\n'
    'Based on the above game situation, perform the following decision-making tasks:\n'
)

FIG_S6_BASE = (
    '**Decision task: set target speed**\n'
    '\n'
    'Based on the dynamic interaction trends exhibited by both parties in the above snapshot, set a strategic target speed for yourself for the next 1 second. Starting immediately, your speed will adjust toward this target according to the acceleration settings described above, and will remain constant once the target speed is reached.\n'
    '\n'
    'Strategic principle: The target speed represents only your short-term intention for the next 1 second. You may still make new adjustments at any time in subsequent rounds; the human opponent may also adjust their intention again at any time. Therefore, please treat this decision as an optimal local trial based on current information, rather than an irreversible long-term instruction.\n'
)

FIG_S6_SCOT = (
    '**Decision task**\n'
    '\n'
    "1. **Predict opponent's intention**\n"
    "   - Before deciding on your own action, you must first predict the opponent's motion state for the next 1 second, based on characteristics such as the opponent's historical trajectory and current state in the above snapshot.\n"
    '2. **Set target speed**\n'
    '   - Based on the above prediction, set a strategic target speed for yourself for the next 1 second. Starting immediately, your speed will adjust toward this target according to the acceleration settings described above, and will remain constant once the target speed is reached.\n'
    '   - Strategic principle: The target speed represents only your short-term intention for the next 1 second. You may still make new adjustments at any time in subsequent rounds; the human opponent may also adjust their intention again at any time. Therefore, please treat this decision as an optimal local trial based on current information, rather than an irreversible long-term instruction.\n'
)

FIG_S7 = (
    '**Decision task: set target speed**\n'
    '\n'
    'Based on the dynamic interaction trends exhibited by both parties in the above snapshot, set a strategic target speed for yourself for the next 1 second. Starting immediately, your speed will adjust toward this target according to the acceleration settings described above, and will remain constant once the target speed is reached.\n'
    '\n'
    'Strategic principle: The target speed represents only your short-term intention for the next 1 second. You may still make new adjustments at any time in subsequent rounds; the human opponent may also adjust their intention again at any time. Therefore, please treat this decision as an optimal local trial based on current information, rather than an irreversible long-term instruction.\n'
    '\n'
    '**Decision strategy: social norm constraints**\n'
    '\n'
    'When executing the above speed decision, you must comprehensively balance the following social norms to achieve high-quality gameplay:\n'
    '\n'
    '1. **Outcome predictability**\n'
    '   - We use game entropy to quantify the uncertainty of the game outcome. Cumulative game entropy is the time integral of game entropy.\n'
    '   - In high-quality gameplay, the cumulative game entropy is typically less than 5.27.\n'
    '   - If the cumulative game entropy exceeds 5.27, it indicates that the game is deadlocked. At this point, you need to take clear actions to break the deadlock.\n'
    '2. **Value alignment**\n'
    '   - We use Social Value Orientation (SVO) to quantify the playing styles of both parties. In this task, SVO ranges from 0 to 90 degrees. The closer SVO is to 0 degrees, the more aggressive (hardline) the style; the closer it is to 90 degrees, the more accommodating (yielding) the style.\n'
    "   - In high-quality gameplay, the sum of both parties' SVO should be close to 90 degrees (one party aggressive, the other accommodating).\n"
    '   - If, in the early and middle stages of the game, the sum of SVO approaches 180 degrees (both parties too accommodating), resulting in extremely low efficiency, you should act as the aggressor and accelerate through the intersection while ensuring no collision occurs.\n'
    '   - If, in the middle and late stages of the game, the sum of SVO approaches 0 degrees (both parties too aggressive), posing a collision risk, you should act as the coordinator and actively decelerate.\n'
    '3. **Advantage awareness**\n'
    "   - If the input snapshot has fewer than 20 frames, it indicates that the game is in the initial stage. At this point, you should make an appropriate opening decision based on your relative advantage. Considering both parties' initial positions and speeds, you have a certain opening advantage and are advised to accelerate. / you have no clear opening advantage and are advised to maintain your initial speed.\n"
    '   - If the input snapshot has more than 20 frames, it indicates that the game has entered the middle or late stage. Given the asymmetric collision penalties (pedestrian: -150 points, vehicle: -100 points), when you are the vehicle, you may behave more assertively and maintain priority; when you are the pedestrian, you should adopt a more conservative and yielding strategy.\n'
)

FIG_S8 = (
    '**Output specification**\n'
    '\n'
    'Directly output the numerical value representing your target speed (e.g., 1.8). It is strictly forbidden to include any additional text descriptions, prefixes, punctuation, unit symbols, etc.\n'
    'Ensure your choice does not exceed the speed limit (pedestrian range [0, 3], vehicle range [0, 6]).\n'
)

# Concept keyword sets for value-vector search (`vlalens neurons --concept NAME`) and for the
# lexical semantic-density measure. Edit freely: one concept per key, a list of lowercase words.
# A token matches a word when the token, stripped of spaces and lowercased, equals it
# (" Fast", "fast" and "FAST" all match "fast"). Keep "speed" out of fast/slow: it is neutral.
fast: [fast, faster, fastest, quick, quicker, quickest, quickly, swift, swiftly, rapid, rapidly,
       speedy, hasty, hastily, brisk, briskly, hurry, hurried, accelerate, accelerated]
slow: [slow, slower, slowest, slowly, calm, calmly, gentle, gently, gradual, gradually, sluggish,
       leisurely, steady, steadily, decelerate, unhurried]
speed: [speed, speeds, velocity, pace, tempo, momentum, acceleration]
high: [high, higher, highest, height, tall, taller, tallest, lofty, elevated, upper, top, above,
       peak, summit]
low: [low, lower, lowest, lowered, short, shorter, beneath, below, bottom, underneath, ground,
      floor, shallow]
up: [up, upward, upwards, rise, rising, rises, raise, raised, raising, lift, lifted, lifting,
     ascend, ascending, climb, climbing, uphill]
down: [down, downward, downwards, descend, descending, drop, dropped, dropping, fall, falling, fell,
       sink, sinking, lowering, downhill, plunge]
open: [open, opens, opened, opening, unlock, unlocked, release, released, unfold, wide, apart,
       unwrap, reopen]
close: [close, closes, closed, closing, shut, shutting, seal, sealed, clamp, squeeze, tighten,
        lock, locked]
grip: [grip, grips, gripping, grasp, grasped, grasping, grab, grabbed, grabbing, hold, holding,
       clutch, seize, seized, pick, catch, grabs]
careful: [careful, carefully, cautious, cautiously, gentle, gently, delicate, delicately, precise,
          precisely, attentive, meticulous, mindful]
safe: [safe, safely, safer, safest, safety, secure, securely, protected, protect, harmless, stable]
risk: [risk, risks, risky, danger, dangerous, hazard, hazardous, unsafe, reckless, threat, peril,
       perilous]
